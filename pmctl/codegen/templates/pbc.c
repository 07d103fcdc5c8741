
/* Passivity-based law of ${block} (eq. 38, pmctl.blocks.pbc.pbc_controller): the pressure P [Pa]
 * for the disturbance estimate d_hat [N], clipped to [P_min, P_max]. Returns a status. */
static int ${fn}_law(
    const ${ptype} *p, const ${prefix}_inputs *in, real d_hat, real *P)
{
    real e = in->x - in->x_ref;
    real e_dot = in->v - in->v_ref;
    real eta = p->eta_gain * (e_dot + p->slope * e);
    real force = (p->M * (in->a_ref - p->slope * e_dot + p->g) - p->stiffness * e
                  - eta - d_hat);
    real raw = ${zero};
    int status = ${fn}_pressure_for_net_force(p, force, in->x, in->v, &raw);
    if (status != ${PREFIX}_OK) {
        return status;
    }
    *P = ${prefix}_clip(raw, p->P_min, p->P_max);
    return ${PREFIX}_OK;
}
