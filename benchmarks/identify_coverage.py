"""Are the identification's 95 % intervals honest? Seeded refits and their linearisation.

Run from the repository root, one process per muscle and experiment on a loaded machine:

    python benchmarks/identify_coverage.py --linear 400 [--reps 20] [--muscles 0 1 2] \
        [--experiments chirp steps] [--T 10 --dt 2e-3] [--stop-after SECONDS] \
        [--rows rows.jsonl] [--out docs/_static/identify_coverage.md]
    python benchmarks/identify_coverage.py --linear 400 --from-rows rows-*.jsonl \
        --out docs/_static/identify_coverage.md
    python benchmarks/identify_coverage.py --static 400

For each of the three muscles of ``tests/identify_cases.py`` (0.5, 3 and 10 times Table 1's
forces; the second with one spring line; not Table 1), with rig-like noise (10 um position,
1 kPa pressure, 2 N force), every repetition draws fresh noise for:

* a static test at 11 pressures from 100 to 600 kPa, 8 contractions each, fitted by
  fit_static; only the points whose true force is above 10 N (5 times the force noise), so
  that fit_static leaves out no slack point and every seed fits the same points;
* two dynamic records of ``--T`` seconds every ``--dt``, fitted jointly with the static points
  by fit_dynamic(free=all coefficients), with the default options (the pressure as measured,
  its noise estimated and accounted for, step records' holds averaged). ``--experiments``:
  ``chirp``, a chirp with mass M and a triangle with 2 M (bandwidth 0.2 Hz); ``steps``, two
  records of sharp pressure steps (piecewise constant on the sample grid, levels drawn
  uniformly over 100-600 kPa and held 1 s), masses M and 2 M;
* a held-out record with mass M, predicted by the fit's validate(): random steps of
  excitation_profile for ``chirp``, another record of sharp steps for ``steps``.

The default records are 20 s at 1 kHz; the docs' table was measured with 10 s at 2 ms
(``--T 10 --dt 2e-3``), since a joint fit of two 20 s records at 1 kHz takes more than 7
minutes on a loaded two-core machine.

``--linear N`` adds what the first repetition's fit, linearised, predicts for seeds 0 to
N - 1: each seed's error -A r0, r0 the residual its noise gives at the truth (position and
force noise, and the pressure noise, through the fit's pressure treatment, on its cosine
modes) and A the estimator's gain (J_w^T J_w)^-1 J_w^T W, divided by the standard errors
that seed's refit would report: the first fit's, each part of the covariance scaled by the
ratio of that seed's own noise estimate to the first fit's (the static points' force noise
from the seed's own fit_static, each record's pressure noise from its own pressure). It
costs one replay of the modes and N static fits, not N joint fits. Reported per muscle and
experiment: the coverage pooled over all coefficients and the worst coefficient's count,
against the criterion (pooled 94-96 %, no coefficient inside fewer than 90 % of the seeds,
360 of 400: z = -4.6 for one coefficient of honest intervals), and the RMS of
(estimate - truth) / standard error (1 for honest intervals). The refits are compared seed
by seed with the linearisation of the same seeds: the largest |z_refit - z_linear| and the
largest difference of any coefficient's count. Not a timing benchmark: it lives here
because it is run by hand and its output is quoted in the docs.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent.parent / "tests"))
from identify_cases import MUSCLES, NOISY_RTOL, STATIC_KEYS, STATIC_PRESSURES, inside
from scipy.fft import dct

from pmctl import COEFFICIENT_KEYS, spring_breakpoint
from pmctl.identify import (
    RIG_NOISE,
    excitation_profile,
    fit_dynamic,
    fit_static,
    measurement_noise,
    synthetic_record,
    synthetic_static,
)
from pmctl.identify._pressure_noise import noise_responses
from pmctl.identify._stats import white_noise_level
from pmctl.model.laws import net_muscle_force


def noisy_experiment(truth, points, seed):
    """Repetition ``seed``'s noisy dynamic records and static points (the refits' and the
    linearisation's draws, which must be the same). Beyond seed 99 the static points' seeds
    (1000 + seed) are those of other seeds' records, whose draws they share; the static
    points carry at most 1 % of any coefficient's variance in the joint fits here."""
    return ([measurement_noise(r, RIG_NOISE, seed=10 * seed + i) for i, r in enumerate(truth)],
            measurement_noise(points, RIG_NOISE, seed=1000 + seed))


def linear_z(fit, coeffs, truth, points, free, seeds, spring):
    """(estimate - truth) / stderr of each seed as ``fit``'s linearisation predicts it.

    Rows: seeds 0 .. seeds - 1 (their noise from :func:`noisy_experiment`); columns: ``free``.
    Each seed's error is -A r0 (A: ``fit``'s gain); its standard errors are ``fit``'s with
    that seed's own noise estimates, as its refit would report them: the static points'
    force noise from the seed's own fit_static, each record's pressure noise from its own
    pressure, each part of the covariance scaled by its estimate's ratio to ``fit``'s.
    (The position noise's part is left as it is: s^2 pools thousands of samples.)
    """
    problem, solution = fit._problem, fit._solution
    Jw = solution.weigh(solution.jacobian)
    gain = solution.weigh(np.linalg.pinv(Jw).T).T[:len(free)]     # A
    sizes = [r["t"].size for r in truth]
    ends = np.cumsum([0, *sizes])

    per_mode = [gain[:, ends[r]:ends[r + 1]]
                @ np.hstack([dr for dr, _ in noise_responses(problem, solution, r,
                                                             fit.pressure_noise[r],
                                                             fit._smooths[r], fit._bands[r])])
                for r in range(len(truth))]
    stderr = np.array([fit.stderr[k] for k in free])
    sigma_x, sigma_f = problem.sigma_x, problem.static["sigma"]
    # the covariance's parts: s^2 (position + static rows) + pressure noise of each record
    pressure = [np.sum(m**2, axis=1) for m in per_mode]
    position = np.sum(gain[:, :ends[-1]] ** 2, axis=1)
    static_gain2 = gain[:, ends[-1]:] ** 2
    s2 = (stderr**2 - sum(pressure)) / (position + static_gain2.sum(axis=1))
    if np.ptp(s2) > 1e-4 * np.max(s2):
        raise RuntimeError(f"the covariance's parts do not add up: s^2 {s2.min()}-{s2.max()}")
    s2 = float(np.mean(s2))
    print("shares of the variance: pressure noise "
          + ", ".join(f"{k} {v:.2f}" for k, v in zip(free, sum(pressure) / stderr**2,
                                                       strict=True))
          + "; static points " + ", ".join(
              f"{k} {v:.2f}" for k, v in zip(free, s2 * static_gain2.sum(axis=1) / stderr**2,
                                            strict=True)), flush=True)
    z = []
    for seed in range(seeds):
        move = np.zeros(len(free))
        variance = s2 * position
        records, static = noisy_experiment(truth, points, seed)
        for r, (rec, noisy) in enumerate(zip(truth, records, strict=True)):
            amplitudes = dct(noisy["P"] - rec["P"], type=1, norm="ortho") / fit.pressure_noise[r]
            move -= per_mode[r] @ amplitudes[:per_mode[r].shape[1]]
            move -= gain[:, ends[r]:ends[r + 1]] @ ((rec["x"] - noisy["x"]) / sigma_x[r])
            variance = variance + (white_noise_level(noisy["P"]) / fit.pressure_noise[r]) ** 2 \
                * pressure[r]
        if static["F"].size != problem.static["F"].size:
            raise RuntimeError("the fit left out static points: pass only taut ones")
        force = net_muscle_force(static["P"], static["x"], 0.0, coeffs)
        move -= gain[:, ends[-1]:] @ ((force - static["F"]) / sigma_f)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            own = fit_static(static, spring=spring).points["sigma"]
        variance = variance + s2 * static_gain2 @ ((own / sigma_f) ** 2)
        z.append(move / np.sqrt(variance))
    return np.array(z)


def taut(points):
    """The static points whose true force is above 5 times the force noise: fit_static leaves
    out slack points (force at most 0), and which of the points near 0 N those are would
    change from seed to seed, the linearisation's static rows with them."""
    keep = points["F"] > 5.0 * RIG_NOISE["F"]
    return {k: np.asarray(v)[keep] for k, v in points.items()}


def step_profile(T, dt, seed, hold=1.0, band=(100e3, 600e3)):
    """Sharp pressure steps ``(t, P)``: levels drawn uniformly over ``band`` [Pa], each held
    ``hold`` seconds, piecewise constant on the sample grid (a step between two samples)."""
    t = np.arange(round(T / dt) + 1) * dt
    levels = np.random.default_rng(seed).uniform(*band, math.ceil(T / hold) + 1)
    return t, levels[np.minimum((t / hold + 1e-9).astype(int), levels.size - 1)]


#: The experiments: two dynamic records (masses M and 2 M) and a held-out one (mass M).
EXPERIMENTS = ("chirp", "steps")


def experiment(kind, coeffs, mass, T, dt):
    """Noise-free records of ``kind``: the two fitted ones and the held-out one."""
    band = (100e3, 600e3)
    kw = {"T": T, "dt": dt, "bandwidth": 0.2, "settle": 0.5}
    if kind == "chirp":
        profiles = [excitation_profile("chirp", band, **kw),
                    excitation_profile("triangle", band, **kw),
                    excitation_profile("steps", band, seed=5, **kw)]
    else:
        profiles = [step_profile(T, dt, seed) for seed in (1, 2, 5)]
    return [synthetic_record(coeffs, profile, M=m, rtol=NOISY_RTOL)
            for profile, m in zip(profiles, (mass, 2 * mass, mass), strict=True)]


def study(index, kind, reps, first=0, linear=0, T=20.0, dt=1e-3, stop=math.inf, save=None):
    """One muscle and experiment: ``reps`` refits from seed ``first`` (none started after
    time.time() passes ``stop``, but always one) and the first one's linearisation; with
    ``save`` (a folder), the z of both are saved there as they come."""
    name, coeffs, spring, mass = MUSCLES[index]
    *truth, held = experiment(kind, coeffs, mass, T, dt)
    points = taut(synthetic_static(coeffs, STATIC_PRESSURES))
    free = [k for k in COEFFICIENT_KEYS if not (spring == "one-range" and k in ("Kn0", "Kn1"))]
    static_hits, dynamic_hits = dict.fromkeys(STATIC_KEYS, 0), dict.fromkeys(free, 0)
    z, predictions, seconds, warned = [], [], [], 0
    predicted = None
    for seed in range(first, first + reps):
        if z and time.time() > stop:
            print(f"{name} {kind}: out of time after {len(z)} refits", flush=True)
            break
        start = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            records, points_seen = noisy_experiment(truth, points, seed)
            static = fit_static(points_seen, spring=spring)
            fit = fit_dynamic(records, M=[mass, 2 * mass], static=static, free=free)
        seconds.append(time.perf_counter() - start)
        warned += any("slack" not in str(w.message) for w in caught)
        for key, ok in inside(static, coeffs, STATIC_KEYS).items():
            static_hits[key] += ok
        for key, ok in inside(fit, coeffs, free).items():
            dynamic_hits[key] += ok
        z.append([(fit.coeffs[k] - coeffs[k]) / fit.stderr[k] for k in free])
        check = fit.validate(measurement_noise(held, RIG_NOISE, seed=5000 + seed), M=mass)
        predictions.append(check.rms_error)
        print(f"{name} {kind} seed {seed}: {seconds[-1]:.0f} s, held-out RMS "
              f"{1e6 * check.rms_error:.1f} um, |z| max {np.max(np.abs(z[-1])):.2f}, z "
              + " ".join(f"{v:+.2f}" for v in z[-1]), flush=True)
        if predicted is None:
            start = time.perf_counter()
            predicted = linear_z(fit, coeffs, truth, points, free,
                                 max(linear, first + reps), spring)
            print(f"{name} {kind}: linearised {predicted.shape[0]} seeds in "
                  f"{time.perf_counter() - start:.0f} s", flush=True)
        if save is not None:
            np.savez(Path(save) / f"{index}-{kind}.npz", linear=predicted, refits=np.array(z),
                     seconds=seconds, held_out=predictions, first=first)
    z = np.array(z)
    rms_z = np.sqrt(np.mean(np.square(z), axis=0))
    print(f"{name} {kind}, inside its 95 % interval of {len(z)}: static "
          + ", ".join(f"{k} {v}" for k, v in static_hits.items()) + "; joint dynamic "
          + ", ".join(f"{k} {v}" for k, v in dynamic_hits.items()) + "; RMS z "
          + ", ".join(f"{k} {v:.2f}" for k, v in zip(free, rms_z, strict=True))
          + f"; runs with a warning {warned}", flush=True)
    return summary(index, kind, predicted, z, seconds, predictions, first, linear)


def summary(index, kind, predicted, z, seconds, held_out, first, linear):
    """The table's row of one muscle and experiment: the linearised z of seeds 0, 1, ...
    (``predicted``), the refits' z from seed ``first``, their fit times and held-out RMS."""
    name, _, spring, _ = MUSCLES[index]
    free = [k for k in COEFFICIENT_KEYS if not (spring == "one-range" and k in ("Kn0", "Kn1"))]
    # the refits against the linearisation of the same seeds
    mine = predicted[first:first + len(z)]
    gap = np.abs(z - mine)
    worst = np.unravel_index(np.argmax(gap), gap.shape)
    count_gap = np.abs(np.sum(np.abs(z) < 1.96, axis=0) - np.sum(np.abs(mine) < 1.96, axis=0))
    print(f"{name} {kind}, refits - linearised z, largest per coefficient: "
          + ", ".join(f"{k} {v:.2f}" for k, v in zip(free, gap.max(axis=0), strict=True)),
          flush=True)
    row = {"muscle": name, "kind": kind, "reps": len(z),
           "seeds": f"{first}-{first + len(z) - 1}" if len(z) > 1 else f"{first}",
           "agree": f"{gap.max():.2f} ({free[worst[1]]})",
           "counts": f"{count_gap.max()}",
           "held_out": f"{1e6 * statistics.median(held_out):.1f} / "
                       f"{1e6 * max(held_out):.1f}",
           "seconds": f"{statistics.median(seconds):.0f}"}
    if linear:
        lin = predicted[:linear]
        hits = np.sum(np.abs(lin) < 1.96, axis=0)
        rms = np.sqrt(np.mean(lin**2, axis=0))
        pooled = 100 * hits.sum() / hits.size / linear
        # its Monte Carlo standard error, from the seeds' own fractions inside: the
        # coefficients of one seed move together (one noise draw sets them all), so the
        # pooled count is not a binomial count of seeds x coefficients
        spread = 100 * np.std(np.mean(np.abs(lin) < 1.96, axis=1), ddof=1) / math.sqrt(linear)
        print(f"{name} {kind}, linearised, seeds 0-{linear - 1}: inside "
              + ", ".join(f"{k} {v}" for k, v in zip(free, hits, strict=True)) + "; RMS z "
              + ", ".join(f"{k} {v:.2f}" for k, v in zip(free, rms, strict=True)), flush=True)
        row |= {"pooled": f"{pooled:.1f} +/- {spread:.1f}",
                "least": f"{hits.min()}/{linear} ({free[int(np.argmin(hits))]})",
                "passes": bool(94.0 <= pooled <= 96.0 and hits.min() >= 0.9 * linear),
                "linear_rms": f"{rms.min():.2f} ({free[int(np.argmin(rms))]}) - "
                              f"{rms.max():.2f} ({free[int(np.argmax(rms))]})"}
    return row


def table(rows, linear):
    """The Markdown table of ``rows`` (one per muscle and experiment)."""
    lines = []
    if linear:
        lines += [f"| muscle | experiment | linearised, seeds 0-{linear - 1}: pooled over the "
                  "coefficients, inside the 95 % interval +/- its Monte Carlo standard error "
                  "[%] | worst coefficient inside | "
                  "RMS of error / stderr, lowest - highest | pooled 94-96 % and none under "
                  f"{0.9 * linear:.0f}/{linear} |",
                  "| --- | --- | --- | --- | --- | --- |"]
        lines += [f"| {r['muscle']} | {r['kind']} | {r['pooled']} | {r['least']} | "
                  f"{r['linear_rms']} | {'met' if r['passes'] else 'NOT met'} |" for r in rows]
        lines += [""]
    lines += ["| muscle | experiment | refits (seeds) | largest \\|z refit - z linearised\\| "
              "| largest difference of a coefficient's count inside | held-out RMS, median / "
              "worst [um] | fit time, median [s] |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r['muscle']} | {r['kind']} | {r['reps']} ({r['seeds']}) | {r['agree']} | "
              f"{r['counts']} | {r['held_out']} | {r['seconds']} |" for r in rows]
    return "\n".join(lines) + "\n"


def saved(folder, index, kind):
    """What :func:`study` saved of muscle ``index``'s experiment ``kind`` in ``folder``."""
    with np.load(Path(folder) / f"{index}-{kind}.npz") as data:
        return {k: data[k] for k in data.files}


def static_coverage(n_seeds):
    """The static fit alone on each two-range muscle's taut points, seeds 1000 to 1000 + n - 1:
    how many of its 95 % intervals hold the truth, per coefficient, and how often it warns
    that P* is not determined (the table of docs/howto/identification.md)."""
    keys = (*STATIC_KEYS, "P_star")
    lines = ["| muscle | " + " | ".join(keys) + " | pooled | \"P* is not determined\" |",
             "|---" * (len(keys) + 3) + "|"]
    for name, coeffs, spring, _ in MUSCLES:
        if spring != "two-range":
            continue
        truth = {**coeffs, "P_star": spring_breakpoint(coeffs)}
        points = taut(synthetic_static(coeffs, STATIC_PRESSURES))
        hits, warned = dict.fromkeys(keys, 0), 0
        for seed in range(1000, 1000 + n_seeds):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                fit = fit_static(measurement_noise(points, RIG_NOISE, seed=seed))
            warned += any("is not determined" in str(w.message) for w in caught)
            for key, ok in inside(fit, truth, keys).items():
                hits[key] += ok
        pooled = sum(hits[k] for k in STATIC_KEYS) / (len(STATIC_KEYS) * n_seeds)
        lines.append(f"| {name} | " + " | ".join(str(hits[k]) for k in keys)
                     + f" | {100 * pooled:.1f} % | {warned} of {n_seeds} |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--static", type=int, default=0, metavar="N",
                        help="only the static fit alone, over N seeds (default: the joint fits)")
    parser.add_argument("--reps", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0,
                        help="seed of the first repetition (default 0)")
    parser.add_argument("--muscles", type=int, nargs="+", default=list(range(len(MUSCLES))),
                        help="indices into MUSCLES (default all)")
    parser.add_argument("--experiments", nargs="+", choices=EXPERIMENTS,
                        default=list(EXPERIMENTS), help="default both")
    parser.add_argument("--T", type=float, default=20.0, help="record length [s] (default 20)")
    parser.add_argument("--dt", type=float, default=1e-3,
                        help="sample interval [s] (default 1e-3)")
    parser.add_argument("--linear", type=int, default=0, metavar="N",
                        help="also the linearised prediction for seeds 0 to N - 1 (default none)")
    parser.add_argument("--stop-after", type=float, default=math.inf, metavar="SECONDS",
                        help="start no refit after this long (each case keeps at least one)")
    parser.add_argument("--save", type=Path, default=None, metavar="DIR",
                        help="save each case's z (linearised and refits) in DIR as they come")
    parser.add_argument("--from-saved", type=Path, default=None, metavar="DIR",
                        help="fit nothing: the table of the cases saved in DIR by --save")
    parser.add_argument("--out", type=Path, default=None, help="Markdown table to write")
    args = parser.parse_args()
    if args.static:
        print(static_coverage(args.static))
        return
    stop = time.time() + args.stop_after
    if args.reps < 1:
        parser.error("--reps must be at least 1 (the linearisation is of the first refit)")
    rows = []
    for kind in args.experiments:
        for i in args.muscles:
            if args.from_saved is None:
                rows.append(study(i, kind, args.reps, args.first_seed, args.linear, args.T,
                                  args.dt, stop, args.save))
                continue
            data = saved(args.from_saved, i, kind)
            rows.append(summary(i, kind, data["linear"], data["refits"], data["seconds"],
                                data["held_out"], int(data["first"]), args.linear))
    text = table(rows, args.linear)
    print(text)
    if args.out is not None:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
