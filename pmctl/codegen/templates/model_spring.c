
/* Breakpoint P* [Pa] of the spring law of ${block} (pmctl.model.coefficients.spring_breakpoint):
 * HUGE_VAL for a one-range law; returns 0 for two distinct parallel lines. */
static int ${fn}_breakpoint(
    const ${ptype} *p, real *p_star)
{
    real slope_gap = p->Kn1 - p->Km1;
    real offset_gap = p->Km0 - p->Kn0;
    if (slope_gap == ${zero}) {
        *p_star = ${huge};
        return offset_gap == ${zero};
    }
    *p_star = offset_gap / slope_gap;
    return 1;
}

/* Damping B0 [N s/m], B1 [N s/(m Pa)] of ${block} at velocity v [m/s], rule "${rule}"
 * (pmctl.model.laws.damping_coefficients). */
static void ${fn}_damping(
    const ${ptype} *p, real v, real *B0, real *B1)
{
    real w = ${weight};
${unused}    *B0 = w * p->B0i + (${one} - w) * p->B0d;
    *B1 = w * p->B1i + (${one} - w) * p->B1d;
}
