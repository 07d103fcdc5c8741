
/* Every state 0. */
static void ${prefix}_zero(${prefix}_state *state)
{
    state->P = ${zero};
    state->x_last = ${zero};
}

/* The PBC has no dynamic state. */
static void ${prefix}_rest(${prefix}_state *state, const ${prefix}_params *params,
${rest_indent}const ${prefix}_inputs *start)
{
    (void)state;
    (void)params;
    (void)start;
}

/* The law's pressure into next. Returns ${PREFIX}_CAUSE_LAW_UNDEFINED where the law is
 * undefined (next untouched). */
static int ${prefix}_update(const ${prefix}_params *params, const ${prefix}_state *state,
${update_indent}const ${prefix}_inputs *in, ${prefix}_state *next)
{
    real P = ${zero};
    (void)state;
    if (${ctrl_fn}_law(&params->${ctrl}, in, ${zero}, &P) != ${PREFIX}_OK) {
        return ${PREFIX}_CAUSE_LAW_UNDEFINED;
    }
    next->P = P;
    return ${PREFIX}_CAUSE_NONE;
}
