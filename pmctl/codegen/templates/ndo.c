
/* Disturbance estimate d_hat = z + c1 x1 + c2 x2 [N] of ${block} (eq. 50,
 * pmctl.blocks.observer.ndo), with x1 = e and x2 = e' + e. */
static real ${fn}_estimate(
    const ${ptype} *p, real z, const ${prefix}_inputs *in)
{
    real x1 = in->x - in->x_ref;
    real x1_dot = in->v - in->v_ref;
    real x2 = x1_dot + x1;
    return z + p->c1 * x1 + p->c2 * x2;
}

/* dz/dt [N/s] of ${block} for the applied pressure P [Pa]. Returns a status code. */
static int ${fn}_rate(
    const ${ptype} *p, real z, const ${prefix}_inputs *in, real P, real *z_dot)
{
    real x1 = in->x - in->x_ref;
    real x1_dot = in->v - in->v_ref;
    real x2 = x1_dot + x1;
    real net = ${zero};
    real model_force;
    int status = ${fn}_net_muscle_force(p, P, in->x, in->v, &net);
    if (status != ${PREFIX}_OK) {
        return status;
    }
    model_force = net - p->M * (p->g + in->a_ref) + p->M * x1_dot;
    *z_dot = -p->c1 * x1_dot - p->c2 / p->M * (model_force + (z + p->c1 * x1 + p->c2 * x2));
    return ${PREFIX}_OK;
}
