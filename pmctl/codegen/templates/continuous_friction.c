
/* Block "${block}" (pmctl.blocks.friction): input v [m/s], output d [N]
 * (pmctl.blocks.friction.friction_force). */
static void ${fn}_outputs(const ${ptype} *p, const real *x, real *y)
{
    (void)x;
    y[${y_d}] = -(p->coulomb * ${tanh}(y[${u_v}] / p->v_s) + p->viscous * y[${u_v}]);
}
