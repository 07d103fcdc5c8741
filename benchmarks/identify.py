"""Benchmark: the dynamic fit of the four damping coefficients on three 10 s records.

Run from the repository root, on an otherwise idle machine:

    python benchmarks/identify.py [--repeat 3]

Scenario: Table 1's muscle C with 3 kg, three 10 s records sampled at 1 kHz (chirp,
triangle, steps, bandwidth 0.3 Hz) with rig-like noise (10 um position, 1 kPa pressure),
the static coefficients known; fit_dynamic with its defaults (damping free, pressure
filtered at half the natural frequency, 2 ms Runge-Kutta steps, a rough ordinary fit and
then the generalised least squares weighted by the filtered pressure noise's cosine modes,
whose covariance is propagated through the same modes). Also timed: the same fit with all ten
coefficients free and the static test's points in the fit. Target: under 30 s for the damping
fit.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from pmctl import COEFFICIENT_KEYS, TABLE1
from pmctl.identify import (
    RIG_NOISE,
    excitation_profile,
    fit_dynamic,
    fit_static,
    measurement_noise,
    synthetic_record,
    synthetic_static,
)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    c = dict(TABLE1["C"])
    kw = {"T": 10.0, "dt": 1e-3, "bandwidth": 0.3, "settle": 0.5}
    start = time.perf_counter()
    truth = [synthetic_record(c, excitation_profile(kind, (150e3, 420e3), seed=2, **kw), M=3.0)
             for kind in ("chirp", "triangle", "steps")]
    generation = time.perf_counter() - start
    records = [measurement_noise(r, RIG_NOISE, seed=i) for i, r in enumerate(truth)]
    static = fit_static(measurement_noise(synthetic_static(c, np.arange(150e3, 451e3, 25e3)),
                                          RIG_NOISE, seed=9))
    known = {**c, "B0i": 0.0, "B1i": 0.0, "B0d": 0.0, "B1d": 0.0}
    cases = {
        "damping (4 free, static known)": lambda: fit_dynamic(records, M=3.0, static=known),
        "joint (10 free, static points in the fit)":
            lambda: fit_dynamic(records, M=3.0, static=static, free=COEFFICIENT_KEYS),
    }
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; load average {os.getloadavg()[0]:.1f}")
    print(f"three 10 s records at 1 kHz generated in {generation:.1f} s")
    for name, run in cases.items():
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            fit = run()
            times.append(time.perf_counter() - start)
        errors = ", ".join(f"{k} {(fit.coeffs[k] - c[k]) / fit.stderr[k]:+.2f}"
                           for k in ("B0i", "B1i", "B0d", "B1d"))
        print(f"{name}: median {statistics.median(times):.1f} s over {args.repeat} "
              f"(min {min(times):.1f} s), {fit.simulations} stacked simulations; residual "
              f"{1e6 * fit.residual_rms:.1f} um; damping error / stderr: {errors}")


if __name__ == "__main__":
    main()
