
void ${prefix}_init(${prefix}_state *state, const ${prefix}_params *params,
${init_indent}const ${prefix}_inputs *start)
{
    /* z(0) that makes d_hat(0) = 0 (the observer's rest state in pmctl.sim.simulate.rest_state) */
    const ${obs_ptype} *o = &params->${obs};
    real e = start->x - start->x_ref;
    state->${obs}.z = -(o->c1 * e + o->c2 * (start->v - start->v_ref + e));
    state->P = params->${ctrl}.P_min;
    state->d_hat = ${zero};
}

void ${prefix}_reset(${prefix}_state *state)
{
    state->${obs}.z = ${zero};
    state->P = ${zero};
    state->d_hat = ${zero};
}

int ${prefix}_step(${prefix}_state *state, const ${prefix}_params *params,
${step_indent}const ${prefix}_inputs *in, ${prefix}_outputs *out)
{
    const ${obs_ptype} *o = &params->${obs};
    real d_hat, P = state->P, z_dot = ${zero};
    int status, observed;
    if (!${prefix}_finite(in)) {
        out->P = state->P;
        out->d_hat = state->d_hat;
        return ${PREFIX}_BAD_INPUT;
    }
    /* the observer's output first, then the law, then the observer's forward-Euler step
     * driven by the pressure applied (pmctl.sim.sampled's order) */
    d_hat = ${obs_fn}_estimate(o, state->${obs}.z, in);
    status = ${ctrl_fn}_law(&params->${ctrl}, in, d_hat, &P);
    if (status != ${PREFIX}_OK) {
        P = state->P;
    }
    observed = ${obs_fn}_rate(o, state->${obs}.z, in, P, &z_dot);
    if (observed == ${PREFIX}_OK) {
        state->${obs}.z = state->${obs}.z + params->Ts * z_dot;
    } else if (status == ${PREFIX}_OK) {
        status = observed;
    }
    state->P = P;
    state->d_hat = d_hat;
    out->P = P;
    out->d_hat = d_hat;
    return status;
}
