
/* Every state 0. */
static void ${prefix}_zero(${prefix}_state *state)
{
    state->${ctrl}.i = ${zero};
${zero_filter}    state->P = ${zero};
    state->x_last = ${zero};
}

/* Integrator at 0 (and the filter at the error x_ref - x) at start. */
static void ${prefix}_rest(${prefix}_state *state, const ${prefix}_params *params,
${rest_indent}const ${prefix}_inputs *start)
{
    (void)params;
    (void)start;
    state->${ctrl}.i = ${zero};
${init_filter}}

/* The PID pressure, then the forward-Euler step of its states, into next. Returns
 * ${PREFIX}_CAUSE_LAW_UNDEFINED where the law is undefined (next untouched). */
static int ${prefix}_update(const ${prefix}_params *params, const ${prefix}_state *state,
${update_indent}const ${prefix}_inputs *in, ${prefix}_state *next)
{
    const ${ctrl_ptype} *p = &params->${ctrl};
    real eps = ${zero}, rate = ${zero}, raw = ${zero}, P = ${zero}, unwind;
    if (${ctrl_fn}_law(p, &state->${ctrl}, in, &eps, &rate, &raw, &P) != ${PREFIX}_OK) {
        return ${PREFIX}_CAUSE_LAW_UNDEFINED;
    }
    /* back-calculation anti-windup; with ki = 0 the integrator is not unwound */
    unwind = (p->ki > ${zero}) ? (P - raw) / (p->ki * p->t_track) : ${zero};
    next->${ctrl}.i = state->${ctrl}.i + params->Ts * (eps + unwind);
${step_filter}    next->P = P;
    return ${PREFIX}_CAUSE_NONE;
}
