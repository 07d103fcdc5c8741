
/* Net muscle force [N] of ${block}'s model at pressure P [Pa], contraction x [m] and
 * velocity v [m/s] (pmctl.model.laws.net_muscle_force). Returns a status code. */
static int ${fn}_net_muscle_force(
    const ${ptype} *p, real P, real x, real v, real *force)
{
    real p_star, K0, K1, B0, B1;
    if (!${fn}_breakpoint(p, &p_star)) {
        return ${PREFIX}_LAW_SPRING;
    }
    K0 = (P < p_star) ? p->Km0 : p->Kn0;
    K1 = (P < p_star) ? p->Km1 : p->Kn1;
    ${fn}_damping(p, v, &B0, &B1);
    *force = p->F0 + p->F1 * P - (B0 + B1 * P) * v - (K0 + K1 * P) * x;
    return ${PREFIX}_OK;
}
