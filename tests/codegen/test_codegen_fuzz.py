"""The generated controller fuzzed under AddressSanitizer and UndefinedBehaviorSanitizer.

A C harness draws parameter sets (half of them valid, the others with members set to NaN,
infinities, 0, -1, negative, huge or tiny values) and, for each, a start and a few hundred
samples: mostly a slow random walk inside the plausible range (so that the law runs), with
single bad samples, bursts of them (long enough to latch a fault), resets, and now and then a
parameter changed between two steps. After every step it checks the documented guarantee of
the header: out.P is finite and inside [P_min, P_max] of the controller block when those limits
are valid (finite, 0 <= P_min < P_max), exactly 0 Pa when they are not, and out.d_hat is
finite; after every init and reset, the same of the pressure they leave to hold (state.P).
The harness and the generated source are built together with the sanitizers; any report of
theirs (on stderr, and a non-zero exit) fails the test.
"""

import os
import re
import subprocess
import zlib

import pytest
from codegen_support import compiler, require  # noqa: F401 - fixture

from pmctl import controller_blocks, ndo
from pmctl.codegen import generate_c
from pmctl.codegen.compiler import FLAGS

TS = 0.01
SAMPLES = 1_000_000
#: The sanitizers, and float-to-int overflow (UB in C, which GCC's "undefined" leaves out).
SANITIZE = ("-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all",
            "-g", "-O1")
#: Every sanitizer report is fatal; leaks and returns of stack addresses are looked for too.
SANITIZER_ENV = {"ASAN_OPTIONS": "detect_leaks=1:detect_stack_use_after_return=1:"
                                 "halt_on_error=1:abort_on_error=0",
                 "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}

LAWS = {
    "pbcndo": lambda: controller_blocks("pbcndo"),
    "pbcndo_zoh": lambda: (controller_blocks("pbcndo")[0], ndo(discretisation="zoh")),
    "pid": lambda: controller_blocks("pid"),
    "pbc": lambda: controller_blocks("pbc"),
}

#: The harness. Its first lines (#defines) come from the generated code: see _harness.
HARNESS = r"""
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pmctl_ctrl.h"

typedef pmctl_ctrl_real real;

/* The parameters are handled as an array of reals: sound only if the struct holds nothing
 * else (as many reals as the generated code lists, no padding). */
#define N_PARAMS (sizeof(pmctl_ctrl_params) / sizeof(real))
typedef char params_hold_only_reals[
    (sizeof(pmctl_ctrl_params) == EXPECTED_PARAMS * sizeof(real)) ? 1 : -1];

#define P_MIN(p) ((p)->LIMITS_BLOCK.P_min)
#define P_MAX(p) ((p)->LIMITS_BLOCK.P_max)

/* xorshift64 */
static unsigned long long rng = 88172645463325252ULL;

static unsigned long long next_u64(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return rng;
}

static double uniform(void) /* [0, 1) */
{
    return (double)(next_u64() >> 11) * (1.0 / 9007199254740992.0);
}

static int chance(double p)
{
    return uniform() < p;
}

static double between(double low, double high)
{
    return low + (high - low) * uniform();
}

static unsigned pick(unsigned n)
{
    return (unsigned)(next_u64() % n);
}

/* A value no sensor should send and no parameter should hold. */
static real special(void)
{
    switch (pick(IS_FLOAT ? 14 : 16)) {
    case 0: return (real)NAN;
    case 1: return (real)INFINITY;
    case 2: return (real)-INFINITY;
    case 3: return (real)0.0;
    case 4: return (real)-1.0;
    case 5: return (real)-exp(between(-20.0, 20.0)); /* a negative value */
    case 6: return (real)1e30;
    case 7: return (real)-1e30;
    case 8: return (real)FLT_MAX;
    case 9: return (real)-FLT_MAX;
    case 10: return (real)FLT_MIN;
    case 11: return (real)exp(between(20.0, 60.0)); /* large, finite */
    case 12: return (real)(IS_FLOAT ? 1e-40 : 1e-310); /* subnormal */
    case 13: return (real)-0.0;
#if !IS_FLOAT
    case 14: return DBL_MAX;
    case 15: return -DBL_MAX;
#endif
    default: return (real)NAN;
    }
}

/* A parameter set to something else: a special value, or scaled (often still valid). */
static real perturb(real value)
{
    if (chance(0.25)) {
        return (real)(value * between(0.0, 3.0));
    }
    if (chance(0.05)) {
        return -value;
    }
    return special();
}

static int limits_valid(const pmctl_ctrl_params *p)
{
    real low = P_MIN(p), high = P_MAX(p);
    return isfinite(low) && isfinite(high) && low >= 0 && low < high;
}

static void perturb_params(pmctl_ctrl_params *p, int heavy)
{
    real values[N_PARAMS];
    unsigned i, count;
    memcpy(values, p, sizeof values);
    if (heavy) {
        double rate = between(0.05, 0.4);
        for (i = 0; i < N_PARAMS; ++i) {
            if (chance(rate)) {
                values[i] = perturb(values[i]);
            }
        }
    } else {
        for (count = 1; count < N_PARAMS && chance(0.5); ++count) {
        }
        for (i = 0; i < count; ++i) {
            unsigned k = pick((unsigned)N_PARAMS);
            /* or the value of another member: equal limits, parallel spring lines */
            values[k] = chance(0.1) ? values[pick((unsigned)N_PARAMS)] : perturb(values[k]);
        }
    }
    memcpy(p, values, sizeof values);
}

/* Defaults (valid), sometimes with a one-range spring law or other valid pressure limits;
 * else perturbed. */
static int draw_params(pmctl_ctrl_params *p)
{
    pmctl_ctrl_default_params(p);
    if (chance(0.5)) {
        if (chance(0.2)) { /* a one-range spring law (Km = Kn) */
            p->LIMITS_BLOCK.Kn0 = p->LIMITS_BLOCK.Km0;
            p->LIMITS_BLOCK.Kn1 = p->LIMITS_BLOCK.Km1;
#if HAS_D_HAT
            p->ndo.Kn0 = p->ndo.Km0;
            p->ndo.Kn1 = p->ndo.Km1;
#endif
        }
        if (chance(0.5)) {
            P_MIN(p) = (real)between(0.0, 2e5);
            P_MAX(p) = (real)between(2.5e5, 8e5);
            switch (pick(3)) {
            case 0: p->safety.P_safe = P_MIN(p); break;
            case 1: p->safety.P_safe = P_MAX(p); break;
            default: p->safety.P_safe = (P_MIN(p) + P_MAX(p)) / 2; break;
            }
        }
        return 1;
    }
    perturb_params(p, chance(0.3));
    return 0;
}

/* The plausible signals: a slow random walk of x (v consistent with it), and of x_ref. */
typedef struct {
    double x, v, x_ref, v_ref, a_ref;
} walk;

static double reflect(double value, double low, double high)
{
    if (value < low) {
        return 2 * low - value;
    }
    if (value > high) {
        return 2 * high - value;
    }
    return value;
}

static void draw_walk(walk *w)
{
    w->x = between(0.005, 0.04);
    w->v = between(-0.05, 0.05);
    w->x_ref = between(0.005, 0.04);
    w->v_ref = between(-0.05, 0.05);
    w->a_ref = between(-0.5, 0.5);
}

static void move(walk *w)
{
    w->v = reflect(w->v + between(-0.005, 0.005), -0.05, 0.05);
    w->x = reflect(w->x + w->v * 0.01 + between(-2e-4, 2e-4), 0.005, 0.04);
    w->v_ref = reflect(w->v_ref + between(-0.002, 0.002), -0.05, 0.05);
    w->x_ref = reflect(w->x_ref + w->v_ref * 0.01, 0.005, 0.04);
    w->a_ref = reflect(w->a_ref + between(-0.05, 0.05), -0.5, 0.5);
}

static void plausible(const walk *w, pmctl_ctrl_inputs *in)
{
    in->x = (real)w->x;
    in->v = (real)w->v;
    in->x_ref = (real)w->x_ref;
    in->v_ref = (real)w->v_ref;
    in->a_ref = (real)w->a_ref;
}

/* A sample the controller must not use: special values, jumps, out-of-range values. */
static void corrupt(pmctl_ctrl_inputs *in)
{
    real *field[5];
    unsigned i;
    field[0] = &in->x;
    field[1] = &in->v;
    field[2] = &in->x_ref;
    field[3] = &in->v_ref;
    field[4] = &in->a_ref;
    switch (pick(6)) {
    case 0: /* every field */
        for (i = 0; i < 5; ++i) {
            *field[i] = special();
        }
        break;
    case 1: /* x jumps */
        in->x = (real)(in->x + (chance(0.5) ? 1 : -1) * between(0.006, 0.1));
        break;
    case 2: /* out of range */
        switch (pick(4)) {
        case 0: in->x = (real)(chance(0.5) ? between(0.5, 10.0) : -between(0.1, 10.0)); break;
        case 1: in->v = (real)((chance(0.5) ? 1 : -1) * between(0.5, 100.0)); break;
        case 2: in->x_ref = (real)(chance(0.5) ? between(0.5, 10.0) : -between(0.1, 10.0));
            break;
        default: in->a_ref = (real)((chance(0.5) ? 1 : -1) * between(100.0, 1e4)); break;
        }
        break;
    default: /* one field */
        *field[pick(5)] = special();
        break;
    }
}

static long long samples = 0, violations = 0, status_count[4], other_status = 0;
static long long start_count[4], sets = 0, valid_sets = 0, changes = 0;

static void report(const char *what, long long set, long long k, int status, real P,
                   real d_hat, const pmctl_ctrl_params *p, const pmctl_ctrl_inputs *in)
{
    real values[N_PARAMS];
    unsigned i;
    if (++violations > 5) {
        return;
    }
    memcpy(values, p, sizeof values);
    printf("violation %s set=%lld sample=%lld status=%d P=%.17g d_hat=%.17g "
           "in=%.17g,%.17g,%.17g,%.17g,%.17g params=", what, set, k, status, (double)P,
           (double)d_hat, (double)in->x, (double)in->v, (double)in->x_ref,
           (double)in->v_ref, (double)in->a_ref);
    for (i = 0; i < N_PARAMS; ++i) {
        printf("%s%.17g", i ? "," : "", (double)values[i]);
    }
    printf("\n");
}

/* The guarantee of the header, for a pressure P commanded with the parameters p. */
static void check(const char *what, long long set, long long k, int status, real P,
                  real d_hat, const pmctl_ctrl_params *p, const pmctl_ctrl_inputs *in)
{
    int good = isfinite(P) && isfinite(d_hat) && status >= 0 && status <= 3;
    if (limits_valid(p)) {
        good = good && P >= P_MIN(p) && P <= P_MAX(p);
    } else {
        good = good && P == 0;
    }
    if (!good) {
        report(what, set, k, status, P, d_hat, p, in);
    }
}

static void count(long long *table, int status)
{
    if (status >= 0 && status <= 3) {
        ++table[status];
    } else {
        ++other_status;
    }
}

static real d_hat_of(const pmctl_ctrl_outputs *out)
{
#if HAS_D_HAT
    return out->d_hat;
#else
    (void)out;
    return 0;
#endif
}

static int start(pmctl_ctrl_state *state, const pmctl_ctrl_params *p, const walk *w,
                 int reset, long long set, long long k)
{
    pmctl_ctrl_inputs in;
    int status;
    plausible(w, &in);
    if (chance(0.1)) {
        corrupt(&in);
    }
    /* whatever the caller's memory held before */
    memset(state, (int)(0xA5 + pick(2) * 0x5A), sizeof *state);
    status = reset ? pmctl_ctrl_reset(state, p, &in) : pmctl_ctrl_init(state, p, &in);
    count(start_count, status);
    /* the pressure held until the first accepted sample */
#if HAS_D_HAT
    check(reset ? "reset" : "init", set, k, status, state->P, state->d_hat, p, &in);
#else
    check(reset ? "reset" : "init", set, k, status, state->P, 0, p, &in);
#endif
    return status;
}

int main(int argc, char **argv)
{
    pmctl_ctrl_params params, drawn;
    pmctl_ctrl_state state;
    pmctl_ctrl_inputs in;
    pmctl_ctrl_outputs out;
    walk w;
    long long total = argc > 2 ? atoll(argv[2]) : 1000000;
    rng ^= argc > 1 ? strtoull(argv[1], NULL, 10) * 0x9E3779B97F4A7C15ULL : 0;
    if (rng == 0) {
        rng = 88172645463325252ULL;
    }
    while (samples < total) {
        long long k, length = 100 + (long long)pick(500), burst = 0;
        valid_sets += draw_params(&params);
        drawn = params;
        draw_walk(&w);
        start(&state, &params, &w, 0, sets, 0);
        for (k = 0; k < length && samples < total; ++k) {
            int status;
            move(&w);
            if (chance(0.002)) {
                /* the parameters changed between two steps: one member, or back */
                ++changes;
                if (chance(0.3)) {
                    params = drawn;
                } else {
                    perturb_params(&params, 0);
                }
            }
            if (chance(0.003)) {
                start(&state, &params, &w, 1, sets, k);
            }
            plausible(&w, &in);
            if (burst == 0 && chance(0.004)) {
                burst = 1 + (long long)pick(40); /* a dropout: long enough to latch a fault */
            }
            if (burst > 0) {
                --burst;
                corrupt(&in);
            } else if (chance(0.03)) {
                corrupt(&in);
            }
            out.P = (real)NAN; /* a step that does not write its outputs is caught */
#if HAS_D_HAT
            out.d_hat = (real)NAN;
#endif
            status = pmctl_ctrl_step(&state, &params, &in, &out);
            ++samples;
            count(status_count, status);
            check("step", sets, k, status, out.P, d_hat_of(&out), &params, &in);
        }
        ++sets;
    }
    printf("n_params=%u samples=%lld violations=%lld ok=%lld held=%lld fault=%lld "
           "bad_params=%lld other=%lld sets=%lld valid_sets=%lld changes=%lld start_ok=%lld "
           "start_held=%lld start_fault=%lld start_bad_params=%lld\n", (unsigned)N_PARAMS,
           samples, violations, status_count[0], status_count[1], status_count[2],
           status_count[3], other_status, sets, valid_sets, changes, start_count[0],
           start_count[1], start_count[2], start_count[3]);
    return violations || other_status ? 1 : 0;
}
"""

PROBE = "int main(void)\n{\n    return 0;\n}\n"


def _harness(code):
    block = "pid" if code.law == "pid" else "pbc"
    prelude = (f"#define EXPECTED_PARAMS {len(code.params)}\n#define LIMITS_BLOCK {block}\n"
               f"#define IS_FLOAT {int(code.real == 'float')}\n"
               f"#define HAS_D_HAT {int('d_hat' in code.outputs)}\n")
    return prelude + HARNESS


def _run(command, **kwargs):
    return subprocess.run(command, capture_output=True, text=True, check=False, **kwargs)


def _require_sanitizers(compiler, tmp_path):  # noqa: F811
    probe = tmp_path / "probe.c"
    probe.write_text(PROBE)
    result = _run([compiler, *SANITIZE, str(probe), "-o", str(tmp_path / "probe")])
    require(result.returncode == 0, f"{compiler} cannot build with {' '.join(SANITIZE)} "
            f"(its sanitizer run-time libraries are missing?): {result.stderr.strip()}")


def _named(line, names):
    """A violation line with the parameters that differ from the defaults, by name."""
    head, _, values = line.partition(" params=")
    changed = [f"{name}={value}" for (name, default), value
               in zip(names.items(), values.split(","), strict=True)
               if float(value) != float(default)]
    return f"{head} changed params: {', '.join(changed) or 'none'}"


@pytest.mark.slow
@pytest.mark.parametrize("law", list(LAWS))
@pytest.mark.parametrize("real", ["double", "float"])
def test_every_pressure_is_finite_and_inside_its_limits_under_sanitizers(
        law, real, tmp_path, compiler):  # noqa: F811
    _require_sanitizers(compiler, tmp_path)
    controller, observer = LAWS[law]()
    # the code's safety is under test, not the loop's stability at Ts (and the fuzzed
    # parameters are anything but the nominal ones)
    code = generate_c(controller, observer, Ts=TS, real=real, out_dir=tmp_path / law,
                      check_stability=False)
    harness = tmp_path / "fuzz.c"
    harness.write_text(_harness(code))
    program = tmp_path / "fuzz"
    build = _run([compiler, *FLAGS, *SANITIZE, f"-I{code.directory}", str(harness),
                  str(code.source), "-o", str(program), "-lm"])
    assert build.returncode == 0, build.stderr
    assert build.stderr == ""

    seed = zlib.crc32(f"{law}-{real}".encode())
    run = _run([str(program), str(seed), str(SAMPLES)], env={**os.environ, **SANITIZER_ENV},
               timeout=300)
    lines = run.stdout.strip().splitlines()
    violations = [_named(line, code.params) for line in lines if line.startswith("violation")]
    assert run.stderr == "", run.stderr[-4000:]                  # no sanitizer report
    assert not violations, f"seed {seed}:\n" + "\n".join(violations)
    assert run.returncode == 0, run.stdout[-4000:]
    counts = {key: int(value) for key, value in re.findall(r"(\w+)=(\d+)", lines[-1])}

    assert counts["n_params"] == len(code.params)
    assert counts["samples"] == SAMPLES
    assert counts["violations"] == counts["other"] == 0
    assert counts["ok"] + counts["held"] + counts["fault"] + counts["bad_params"] == SAMPLES
    # every path is exercised, the law most of all
    assert counts["ok"] >= 0.1 * SAMPLES, counts
    for status in ("held", "fault", "bad_params"):
        assert counts[status] >= 0.01 * SAMPLES, counts
    assert counts["start_held"] == 0                             # init never holds
    for status in ("start_ok", "start_fault", "start_bad_params"):
        assert counts[status] >= 100, counts
