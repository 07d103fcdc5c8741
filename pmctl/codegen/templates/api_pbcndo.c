
/* Every state 0. */
static void ${prefix}_zero(${prefix}_state *state)
{
    state->${obs}.z = ${zero};
    state->P = ${zero};
    state->d_hat = ${zero};
    state->x_last = ${zero};
}

/* z(0) that makes d_hat(0) = 0 at start (the observer's rest state in
 * pmctl.sim.simulate.rest_state). */
static void ${prefix}_rest(${prefix}_state *state, const ${prefix}_params *params,
${rest_indent}const ${prefix}_inputs *start)
{
    const ${obs_ptype} *o = &params->${obs};
    real e = start->x - start->x_ref;
    state->${obs}.z = -(o->c1 * e + o->c2 * (start->v - start->v_ref + e));
}

/* The observer's estimate, the law's pressure, then the observer's step to the next sample
 * driven by the pressure applied (pmctl.sim.sampled's order), into next. Returns
 * ${PREFIX}_CAUSE_LAW_UNDEFINED where the law is undefined (next untouched). */
static int ${prefix}_update(const ${prefix}_params *params, const ${prefix}_state *state,
${update_indent}const ${prefix}_inputs *in, ${prefix}_state *next)
{
    const ${obs_ptype} *o = &params->${obs};
    real d_hat = ${obs_fn}_estimate(o, state->${obs}.z, in);
    real P = ${zero}, z_dot = ${zero};
    if (${ctrl_fn}_law(&params->${ctrl}, in, d_hat, &P) != ${PREFIX}_OK
        || ${obs_fn}_rate(o, state->${obs}.z, in, P, &z_dot) != ${PREFIX}_OK) {
        return ${PREFIX}_CAUSE_LAW_UNDEFINED;
    }
    next->${obs}.z = state->${obs}.z + ${obs_step} * z_dot;
    next->P = P;
    next->d_hat = d_hat;
    return ${PREFIX}_CAUSE_NONE;
}
