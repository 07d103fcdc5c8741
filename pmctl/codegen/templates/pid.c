
/* PID law of ${block} (pmctl.blocks.pid.pid_controller): the error eps [m], its rate [m/s], the
 * unlimited pressure raw [Pa] and P = clip(raw, P_min, P_max). Returns a status code. */
static int ${fn}_law(
    const ${ptype} *p, const ${stype} *s, const ${prefix}_inputs *in, real *eps, real *rate,
    real *raw, real *P)
{
    *eps = in->x_ref - in->x;
    *rate = ${rate};
    *raw = p->kp * *eps + p->ki * s->i + p->kd * *rate;
${feedforward}    *P = ${prefix}_clip(*raw, p->P_min, p->P_max);
    return ${PREFIX}_OK;
}
