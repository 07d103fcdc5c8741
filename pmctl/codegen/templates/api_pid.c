
void ${prefix}_init(${prefix}_state *state, const ${prefix}_params *params,
${init_indent}const ${prefix}_inputs *start)
{
    (void)start;
    state->${ctrl}.i = ${zero};
${init_filter}    state->P = params->${ctrl}.P_min;
}

void ${prefix}_reset(${prefix}_state *state)
{
    state->${ctrl}.i = ${zero};
${reset_filter}    state->P = ${zero};
}

int ${prefix}_step(${prefix}_state *state, const ${prefix}_params *params,
${step_indent}const ${prefix}_inputs *in, ${prefix}_outputs *out)
{
    const ${ctrl_ptype} *p = &params->${ctrl};
    real eps = ${zero}, rate = ${zero}, raw = ${zero}, P = state->P, unwind;
    int status;
    if (!${prefix}_finite(in)) {
        out->P = state->P;
        return ${PREFIX}_BAD_INPUT;
    }
    status = ${ctrl_fn}_law(p, &state->${ctrl}, in, &eps, &rate, &raw, &P);
    if (status != ${PREFIX}_OK) {
        out->P = state->P;      /* hold the last pressure, keep the states */
        return status;
    }
    /* back-calculation anti-windup; with ki = 0 the integrator is not unwound */
    unwind = (p->ki > ${zero}) ? (P - raw) / (p->ki * p->t_track) : ${zero};
    state->${ctrl}.i = state->${ctrl}.i + params->Ts * (eps + unwind);
${step_filter}    state->P = P;
    out->P = P;
    return status;
}
