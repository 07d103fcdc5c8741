
void ${prefix}_init(${prefix}_state *state, const ${prefix}_params *params,
${init_indent}const ${prefix}_inputs *start)
{
    (void)start;
    state->P = params->${ctrl}.P_min;
}

void ${prefix}_reset(${prefix}_state *state)
{
    state->P = ${zero};
}

int ${prefix}_step(${prefix}_state *state, const ${prefix}_params *params,
${step_indent}const ${prefix}_inputs *in, ${prefix}_outputs *out)
{
    real P = state->P;
    int status;
    if (!${prefix}_finite(in)) {
        out->P = state->P;
        return ${PREFIX}_BAD_INPUT;
    }
    status = ${ctrl_fn}_law(&params->${ctrl}, in, ${zero}, &P);
    if (status != ${PREFIX}_OK) {
        P = state->P;
    }
    state->P = P;
    out->P = P;
    return status;
}
