
/* Block "${block}" (pmctl.pressure_valve): input P_cmd [Pa]; state P [Pa]; outputs P [Pa],
 * P_dot [Pa/s]. */
static real ${fn}_clip(real value, real low, real high)
{
    /* min(max(value, low), high), as Python evaluates it */
    real y = (low > value) ? low : value;
    return (high < y) ? high : y;
}

static real ${fn}_rate(const ${ptype} *p, const real *x, const real *y)
{
    real rate = (${fn}_clip(y[${u_cmd}], p->P_min, p->P_max) - x[${s_P}]) / p->tau;
${slew}    return rate;
}

static void ${fn}_outputs(const ${ptype} *p, const real *x, real *y)
{
    y[${y_P}] = x[${s_P}];
    y[${y_rate}] = ${fn}_rate(p, x, y);
}

static int ${fn}_derivative(const ${ptype} *p, const real *x, const real *y, real *dx)
{
    dx[${s_P}] = ${fn}_rate(p, x, y);
    return 0;
}
