
/* Block "${block}" (pmctl.muscle_plant, damping "${rule}"): inputs P [Pa], d [N];
 * states and outputs x [m], v [m/s]. */
static void ${fn}_outputs(const ${ptype} *p, const real *x, real *y)
{
    (void)p;
    y[${y_x}] = x[${s_x}];
    y[${y_v}] = x[${s_v}];
}

static int ${fn}_derivative(const ${ptype} *p, const real *x, const real *y, real *dx)
{
    real force = 0.0;
    int status = ${fn}_net_muscle_force(p, y[${u_P}], x[${s_x}], x[${s_v}], &force);
    dx[${s_x}] = x[${s_v}];
    dx[${s_v}] = (force - p->M * p->g + y[${u_d}]) / p->M;
    return status;
}
