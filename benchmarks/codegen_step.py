"""Benchmark: cost of one generated C step, its object code size, and the same step in Python.

Run from the repository root, on an otherwise idle machine:

    python benchmarks/codegen_step.py [--calls 2000000] [--repeat 7]

For each controller (PBCNDO, PBC, PID with the paper's defaults, plant C2's scenario) and
arithmetic type, the generated code is compiled at -O2 with pmctl.codegen's flags, together
with a small C driver that calls <prefix>_step on the inputs a 10 s SIL run recorded (1001
samples, replayed cyclically) and times the calls with clock_gettime. The object size is
`size` of <prefix>.o (text, data, bss); where arm-none-eabi-gcc is installed, also of the float
code built for an Arm Cortex-M4F (CORTEX_M4F_FLAGS), with the stack of its step
(-fstack-usage). For comparison: the step called from Python through
ctypes, and the Python blocks' evaluation at one sample (outputs and forward-Euler update,
as pmctl.sim.sampled makes it). Times are medians of --repeat runs.
"""

from __future__ import annotations

import argparse
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pmctl.blocks.loops import paper_loop
from pmctl.codegen import build, find_compiler, generate_c
from pmctl.codegen.compiler import CORTEX_M4F_FLAGS, FLAGS, compile_c
from pmctl.sim.sampled import simulate_sampled

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "PREFIX.h"

static const double table[][5] = {
TABLE
};

int main(int argc, char **argv)
{
    long n = argc > 1 ? atol(argv[1]) : 1000000L, k;
    size_t rows = sizeof table / sizeof table[0];
    PREFIX_params params;
    PREFIX_state state;
    PREFIX_inputs in[sizeof table / sizeof table[0]];
    PREFIX_outputs out;
    struct timespec t0, t1;
    double sum = 0.0;
    size_t i;
    for (i = 0; i < rows; i++) {
        in[i].x = (PREFIX_real)table[i][0];
        in[i].v = (PREFIX_real)table[i][1];
        in[i].x_ref = (PREFIX_real)table[i][2];
        in[i].v_ref = (PREFIX_real)table[i][3];
        in[i].a_ref = (PREFIX_real)table[i][4];
    }
    PREFIX_default_params(&params);
    PREFIX_init(&state, &params, &in[0]);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n; k++) {
        if (k % (long)rows == 0) {
            PREFIX_init(&state, &params, &in[0]);
        }
        sum += (double)PREFIX_step(&state, &params, &in[k % (long)rows], &out);
        sum += (double)out.P;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.6f %g\n", (double)(t1.tv_sec - t0.tv_sec) * 1e9
           + (double)(t1.tv_nsec - t0.tv_nsec), sum);
    return 0;
}
"""

CASES = [("pbcndo", "double"), ("pbcndo", "float"), ("pbc", "double"), ("pid", "double"),
         ("pid", "float")]


def c_step_ns(code, table, folder, calls, repeat, cc):
    driver = folder / f"{code.prefix}_bench.c"
    rows = ",\n".join("    {" + ", ".join(repr(float(v)) for v in row) + "}" for row in table)
    driver.write_text(DRIVER.replace("PREFIX", code.prefix).replace("TABLE", rows))
    exe = folder / f"{code.prefix}_bench"
    subprocess.run([cc, *FLAGS, "-O2", f"-I{code.directory}", str(code.source), str(driver),
                    "-o", str(exe), "-lm"], check=True)
    times = [float(subprocess.run([str(exe), str(calls)], capture_output=True, text=True,
                                  check=True).stdout.split()[0]) / calls
             for _ in range(repeat)]
    return statistics.median(times)


def object_size(code, folder, cc, *, size="size", extra=(), name=None):
    """text, data, bss [bytes] of the code built at -O2 (with ``extra`` flags), and the object."""
    obj = compile_c([code.source], folder / f"{name or code.prefix}.o", cc=cc, opt="-O2",
                    shared=False, include=[code.directory], extra=extra)
    text, data, bss = subprocess.run([size, str(obj)], capture_output=True, text=True,
                                     check=True).stdout.splitlines()[1].split()[:3]
    return (int(text), int(data), int(bss)), obj


def python_sample_us(loop, table, repeat):
    """The Python blocks at one sample: observer output, law, observer update (PBCNDO)."""
    blocks = {b.name: b for b in loop.syslist}
    pbc, obs = blocks["pbc"], blocks["ndo"]
    z = 0.0

    def run():
        nonlocal z
        for x, v, x_ref, v_ref, a_ref in table:
            d_hat = obs.outfcn(0.0, [z], [x, v, x_ref, v_ref, a_ref, 0.0], obs.params)[0]
            P = pbc.outfcn(0.0, [], [x, v, x_ref, v_ref, a_ref, d_hat], pbc.params)[0]
            z = z + 0.01 * obs.updfcn(0.0, [z], [x, v, x_ref, v_ref, a_ref, P], obs.params)[0]

    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) / len(table) * 1e6)
    return statistics.median(times)


def ctypes_step_us(compiled, table, repeat):
    times = []
    for _ in range(repeat):
        compiled.init(*table[0])
        start = time.perf_counter()
        for row in table:
            compiled.step(*row)
        times.append((time.perf_counter() - start) / len(table) * 1e6)
    return statistics.median(times)


def cortex_m4f_size(code, folder):
    """text, data, bss [bytes] of the Cortex-M4F object and the stack of its step [bytes]."""
    arm = shutil.which("arm-none-eabi-gcc")
    if arm is None:
        return None
    sizes, obj = object_size(code, folder, arm, size=arm.replace("-gcc", "-size"),
                             extra=(*CORTEX_M4F_FLAGS, "-fstack-usage"),
                             name=f"{code.prefix}_m4f")
    stack = next(int(line.split()[1]) for line in obj.with_suffix(".su").read_text().splitlines()
                 if line.split()[0].endswith(f"{code.prefix}_step"))
    return (*sizes, stack)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2_000_000)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    cc = find_compiler()
    if cc is None:
        sys.exit("no C compiler found")
    version = subprocess.run([cc, "--version"], capture_output=True, text=True,
                             check=True).stdout.splitlines()[0]
    print(f"machine: {platform.machine()}, {platform.processor() or '?'}; {version}; "
          f"Python {platform.python_version()}")
    print(f"{'controller':<18} {'C step':>10} {'text':>7} {'data':>5} {'bss':>4}")
    folder = Path(tempfile.mkdtemp())
    tables, results = {}, {}
    for controller, real in CASES:
        loop = paper_loop(controller, "C2")
        if controller not in tables:
            # the paper's Ts = 10 ms, which the stability check refuses on C2: this times
            # the code, not the loop
            double = build(generate_c(loop, Ts=0.01, out_dir=folder / f"{controller}_sil",
                                      check_stability=False))
            sil = simulate_sampled(loop, T=10.0, digital=double, check_stability=False)
            tables[controller] = [tuple(float(r[k]) for k in ("x", "v", "x_ref", "v_ref",
                                                               "a_ref"))
                                  for r in sil.controller_inputs]
        code = generate_c(loop, Ts=0.01, real=real, prefix=f"{controller}_{real}",
                          out_dir=folder / f"{controller}_{real}", check_stability=False)
        ns = c_step_ns(code, tables[controller], folder, args.calls, args.repeat, cc)
        (text, data, bss), _ = object_size(code, folder, cc)
        results[(controller, real)] = (ns, code)
        print(f"{controller + ' ' + real:<18} {ns:7.1f} ns {text:7d} {data:5d} {bss:4d}")
        m4f = cortex_m4f_size(code, folder) if real == "float" else None
        if m4f:
            print(f"{'  Cortex-M4F':<18} {'':>10} {m4f[0]:7d} {m4f[1]:5d} {m4f[2]:4d}   "
                  f"step stack {m4f[3]} B")
    ns, code = results[("pbcndo", "double")]
    loop = paper_loop("pbcndo", "C2")
    via_ctypes = ctypes_step_us(build(code), tables["pbcndo"], args.repeat)
    in_python = python_sample_us(loop, tables["pbcndo"], args.repeat)
    print(f"PBCNDO double: C step {ns:.1f} ns per call (target < 1000 ns; at 1 kHz "
          f"{ns * 1e-9 * 1e3 * 100:.4f} % of a core)")
    print(f"  the same step from Python via ctypes: {via_ctypes:.2f} us per call")
    print(f"  the Python blocks at one sample (pmctl.sim.sampled's work): {in_python:.1f} us "
          f"= {in_python * 1e3 / ns:.0f} x the C step")


if __name__ == "__main__":
    main()
