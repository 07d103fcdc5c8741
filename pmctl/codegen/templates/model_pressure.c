
/* Pressure P [Pa] at which the net muscle force of ${block}'s model is force [N]
 * (pmctl.model.laws.pressure_for_net_force). Returns a status code. */
static int ${fn}_pressure_for_net_force(
    const ${ptype} *p, real force, real x, real v, real *P)
{
    real p_star, B0, B1, p_at, k_star, K0, K1, H1;
    int one_range, low;
    if (!${fn}_breakpoint(p, &p_star)) {
        return ${PREFIX}_LAW_SPRING;
    }
    ${fn}_damping(p, v, &B0, &B1);
    /* a one-range law (P* = inf) is all Km branch; elsewhere both branches agree at P* */
    one_range = p_star == ${huge};
    p_at = one_range ? ${zero} : p_star;
    k_star = p->Km0 + p->Km1 * p_at;
    low = one_range || (force < p->F0 + p->F1 * p_at - (B0 + B1 * p_at) * v - k_star * x);
    K0 = low ? p->Km0 : p->Kn0;
    K1 = low ? p->Km1 : p->Kn1;
    H1 = p->F1 - B1 * v - K1 * x;
    if (H1 <= ${zero}) {
        return ${PREFIX}_LAW_H1;
    }
    *P = (force - p->F0 + B0 * v + K0 * x) / H1;
    return ${PREFIX}_OK;
}
