r"""Scoring the tuned designs on fresh plants, with bootstrap intervals, and their stable region.

* :func:`score_design`: the tuned gains of a design on 200 fresh plants
  (:data:`SCORING_PLANTS`: +/-10 %, seed 1, which the tuning never saw) and
  fresh sensor noise (seeds 1000 + i), over the full 10 s of eq. 54, one
  batch for all plants; per plant the RMS error, the largest error after the
  first period, the IAE, the peak pressure and the RMS and largest pressure rate;
* :func:`bootstrap` and :func:`paired_ratio`: percentile bootstrap intervals
  of a statistic over the plants, and of the ratio of two designs' statistics
  on the same plants (resampled together, so the plants' spread cancels);
* :func:`stability_region`: where a design's gains stay stable when the rig's
  valve lag and sample period change (:data:`STABILITY_CRITERION`).

:func:`score_study` scores every design on both rigs once per process and
figures 15-17 draw from it.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import trapezoid

from ...sim.metrics import window
from ...sim.sampled import position_sensor, simulate_sampled_batch
from ..evaluation import rig_loop, run_plants
from ..scoring import REALISTIC_RIG, PlantSet, as_rig
from .designs import DESIGNS, tuned_entry

__all__ = ["BOOTSTRAP_RESAMPLES", "SCORING_PLANTS", "STABILITY_CRITERION", "DesignScores",
           "bootstrap", "over_plants", "paired_ratio", "score_design", "score_study",
           "stability_region"]

#: The fresh plants the tuned designs are scored on: 200, +/-10 %, seed 1 (tuning used seed 0).
SCORING_PLANTS = {"n": 200, "uncertainty": 0.1, "seed": 1}
#: Resamples of every bootstrap interval (seeded, :func:`bootstrap`).
BOOTSTRAP_RESAMPLES = 2000
#: Sensor seed of scoring plant 0 (plant i: 1000 + i; the tuning's were 0-19).
SCORING_SENSOR_SEED = 1000
#: What :func:`stability_region` calls stable, on each (valve lag, sample period).
STABILITY_CRITERION = ("nominal plant C, 10 N Coulomb friction, the realistic sensor (10 um, "
                       "30 um noise), one period of eq. 54 (4 s): stable if the run finishes, "
                       "the RMS error over its second half is below 5 mm and the commanded "
                       "pressure is at a limit (0 or 600 kPa) on under 5 % of those samples")


@dataclass
class DesignScores:
    """Per-plant results of one tuned design on one rig (arrays of n, NaN where a plant failed).

    Parameters
    ----------
    design, rig, label : str
        Design name, rig and label.
    params : dict
        The tuned overrides it ran with.
    rms_error, max_error_after_first_period, iae : numpy.ndarray
        RMS error [m], max abs(e) from 4 s on [m], IAE [m s].
    peak_pressure, rms_pressure_rate, max_pressure_rate : numpy.ndarray
        Peak pressure [Pa]; RMS and largest sample-to-sample pressure rate [Pa/s].
    failures : list
        None for a plant that ran, else why it failed.
    """

    design: str
    rig: str
    label: str
    params: dict
    rms_error: np.ndarray
    max_error_after_first_period: np.ndarray
    iae: np.ndarray
    peak_pressure: np.ndarray
    rms_pressure_rate: np.ndarray
    max_pressure_rate: np.ndarray
    failures: list


def _scoring_rig(rig):
    rig = as_rig(rig)
    return replace(rig, sensor_seed=SCORING_SENSOR_SEED) if rig.sampled else rig


def score_design(name, rig, *, n=SCORING_PLANTS["n"], T=10.0, tuned_on=None, path=None):
    """Score a design's committed tuned gains on fresh plants.

    Parameters
    ----------
    name : str
        A key of :data:`~pmctl.studies.comparison.DESIGNS`.
    rig : {"ideal", "realistic"}
        The rig it runs on.
    n : int, default 200
        Number of scoring plants (the first n of :data:`SCORING_PLANTS`'s draw).
    T : float, default 10.0
        Simulated time [s].
    tuned_on : {"ideal", "realistic"}, optional
        Which rig's gains to use; default ``rig``.
    path : str or Path, optional
        Tuned-gains file; default the committed one.

    Returns
    -------
    DesignScores
        Per-plant metrics.

    Examples
    --------
    >>> from pmctl.studies.comparison.study import score_design
    >>> scores = score_design("pbcndo", "ideal", n=3, T=1.0)
    >>> scores.rms_error.shape, scores.failures
    ((3,), [None, None, None])
    """
    entry = tuned_entry(name, tuned_on or rig, path)
    plants = PlantSet(**{**SCORING_PLANTS, "n": int(n)})
    scoring_rig = _scoring_rig(rig)
    loop = rig_loop(DESIGNS[name].controller, scoring_rig, plants)
    t, e, P, failures = run_plants(loop, entry["params"], rig=scoring_rig, plants=plants, T=T)
    if t is None:
        nan = np.full(plants.n, np.nan)
        return DesignScores(name, rig, entry["label"], entry["params"], nan, nan, nan, nan, nan,
                            nan, failures)
    later = window(t, min(4.0, t[-1] / 2))
    rates = np.diff(P, axis=1) / np.diff(t)
    with np.errstate(invalid="ignore"):
        return DesignScores(
            name, rig, entry["label"], entry["params"], np.sqrt(np.mean(e**2, axis=1)),
            np.max(np.abs(e[:, later]), axis=1), trapezoid(np.abs(e), t, axis=1),
            np.max(P, axis=1), np.sqrt(np.mean(rates**2, axis=1)),
            np.max(np.abs(rates), axis=1), failures)


def _percentile(values, q):
    """The q-th percentile along the last axis, linear between order statistics.

    As numpy's default, except that +inf (a failed plant) gives +inf, not NaN, when it is
    one of the two order statistics used.
    """
    ordered = np.sort(values, axis=-1)
    position = q / 100.0 * (ordered.shape[-1] - 1)
    low = math.floor(position)
    high, frac = min(low + 1, ordered.shape[-1] - 1), position - low
    a, b = ordered[..., low], ordered[..., high]
    if frac == 0.0:
        return a
    with np.errstate(invalid="ignore"):
        return np.where(np.isinf(b), b, a + frac * (b - a))


def _statistic(kind):
    if kind == "median":
        return lambda values: _percentile(values, 50.0)
    found = re.fullmatch(r"p(\d+(\.\d+)?)", str(kind))
    if found and 0.0 <= float(found.group(1)) <= 100.0:
        return lambda values: _percentile(values, float(found.group(1)))
    raise ValueError(f"statistic must be 'median' or 'pNN' with NN in 0-100, got {kind!r}")


def over_plants(values, statistic="median"):
    """A statistic of per-plant values, a failed plant (NaN) counting as +inf.

    Parameters
    ----------
    values : array
        One value per plant.
    statistic : str, default "median"
        ``"median"`` or ``"pNN"``, linear between order statistics as numpy's default.

    Returns
    -------
    float
        The statistic, in the unit of ``values`` (+inf if a failed plant decides it).

    Examples
    --------
    >>> from pmctl.studies.comparison.study import over_plants
    >>> over_plants([1.0, 2.0, 3.0, float("nan")]), over_plants([1.0, float("nan")], "p95")
    (2.5, inf)
    """
    values = np.asarray(values, dtype=float)
    return float(_statistic(statistic)(np.where(np.isnan(values), np.inf, values)))


def bootstrap(values, statistic="median", *, resamples=BOOTSTRAP_RESAMPLES, seed=0, level=0.95):
    """A statistic over plants and its percentile bootstrap interval.

    Parameters
    ----------
    values : array
        One value per plant (NaN, a failed plant, counts as +inf: worse than any).
    statistic : str, default "median"
        ``"median"`` or ``"pNN"`` (the NN-th percentile, e.g. ``"p95"``).
    resamples : int, default 2000
        Bootstrap resamples (plants drawn with replacement).
    seed : int, default 0
        Seed of the resampling.
    level : float, default 0.95
        Coverage of the interval.

    Returns
    -------
    tuple of float
        (estimate, low, high) in the unit of ``values``.

    Examples
    --------
    >>> import numpy as np
    >>> from pmctl.studies.comparison.study import bootstrap
    >>> est, low, high = bootstrap(np.arange(1.0, 102.0))
    >>> est, bool(low < 51.0 < high)
    (51.0, True)
    """
    values = np.where(np.isnan(values), np.inf, np.asarray(values, dtype=float))
    function = _statistic(statistic)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, values.size, (resamples, values.size))
    tail = 50.0 * (1.0 - level)
    spread = function(values[draws])
    return (float(function(values)), float(_percentile(spread, tail)),
            float(_percentile(spread, 100.0 - tail)))


def paired_ratio(a, b, statistic="median", *, resamples=BOOTSTRAP_RESAMPLES, seed=0,
                 level=0.95):
    """Ratio of a statistic of ``a`` over that of ``b``, same plants resampled together.

    Parameters
    ----------
    a, b : array
        One value per plant, the same plants in the same order.
    statistic, resamples, seed, level
        As for :func:`bootstrap`.

    Returns
    -------
    tuple of float
        (ratio, low, high); a ratio whose interval lies below 1 says ``a`` is
        smaller than ``b`` at that level.

    Examples
    --------
    >>> import numpy as np
    >>> from pmctl.studies.comparison.study import paired_ratio
    >>> b = np.linspace(1.0, 2.0, 50)
    >>> paired_ratio(0.5 * b, b)
    (0.5, 0.5, 0.5)
    """
    a = np.where(np.isnan(a), np.inf, np.asarray(a, dtype=float))
    b = np.where(np.isnan(b), np.inf, np.asarray(b, dtype=float))
    function = _statistic(statistic)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, a.size, (resamples, a.size))
    tail = 50.0 * (1.0 - level)
    with np.errstate(invalid="ignore"):            # inf / inf: both failed
        spread = function(a[draws]) / function(b[draws])
        ratio = function(a) / function(b)
    spread = np.where(np.isnan(spread), np.inf, spread)
    return (float(ratio), float(_percentile(spread, tail)),
            float(_percentile(spread, 100.0 - tail)))


@functools.lru_cache(maxsize=4)
def score_study(n=SCORING_PLANTS["n"], T=10.0):
    """Every design on both rigs with its own rig's tuned gains, scored once per process.

    Parameters
    ----------
    n : int, default 200
        Scoring plants.
    T : float, default 10.0
        Simulated time [s].

    Returns
    -------
    dict
        ``{(design, rig): DesignScores}`` for every design of
        :data:`~pmctl.studies.comparison.DESIGNS` and rig ``"ideal"``, ``"realistic"``.
    """
    return {(name, rig): score_design(name, rig, n=n, T=T)
            for rig in ("ideal", "realistic") for name in DESIGNS}


def stability_region(name, *, valve_taus=(0.0075, 0.015, 0.03, 0.06, 0.12),
                     periods=(0.0025, 0.005, 0.01, 0.02, 0.04), T=4.0, path=None):
    """RMS error and stability of a design's realistic-rig gains on other valves and periods.

    Parameters
    ----------
    name : str
        A key of :data:`~pmctl.studies.comparison.DESIGNS`.
    valve_taus : tuple of float, optional
        Valve time constants [s], > 0; default 7.5, 15, 30, 60 and 120 ms.
    periods : tuple of float, optional
        Sample periods [s] of controller and observer, > 0; default 2.5, 5,
        10, 20 and 40 ms.
    T : float, default 4.0
        Simulated time [s] (one period of eq. 54).
    path : str or Path, optional
        Tuned-gains file; default the committed one.

    Returns
    -------
    dict
        Arrays of shape (len(periods), len(valve_taus)), NaN where a run
        failed: ``rms_error`` [m], ``max_abs_error`` [m] and ``iae`` [m s]
        over the second half of each run, ``peak_pressure`` [Pa], and
        ``stable`` (bool, :data:`STABILITY_CRITERION`).

    Notes
    -----
    One :func:`~pmctl.sim.sampled.simulate_sampled_batch` per sample period,
    its members the valve time constants (``valve.tau``); the rest of the rig
    is :data:`~pmctl.studies.scoring.REALISTIC_RIG`.
    """
    entry = tuned_entry(name, "realistic", path)
    loop = rig_loop(DESIGNS[name].controller, REALISTIC_RIG)
    rig = REALISTIC_RIG
    sensor = position_sensor(rig.resolution, rig.noise, rig.velocity_tau, seed=0)
    taus = np.asarray(valve_taus, dtype=float)
    shape = (len(periods), taus.size)
    out = {k: np.full(shape, np.nan) for k in ("rms_error", "max_abs_error", "iae",
                                                "peak_pressure")}
    out["stable"] = np.zeros(shape, bool)
    for row, Ts in enumerate(periods):
        try:
            batch = simulate_sampled_batch(loop, {**entry["params"], "valve.tau": taus}, T=T,
                                           Ts=Ts, sensor=sensor)
        except (ValueError, ArithmeticError):
            continue
        later = window(batch.time, T / 2)
        t, e = batch.time[later], batch.signal("e")[:, later]
        P_cmd = batch.signal("P_cmd")[:, later]
        at_limit = np.mean((P_cmd <= rig.P_min + 1.0) | (P_cmd >= rig.P_max - 1.0), axis=1)
        with np.errstate(invalid="ignore"):
            out["rms_error"][row] = np.sqrt(np.mean(e**2, axis=1))
            out["max_abs_error"][row] = np.max(np.abs(e), axis=1)
            out["iae"][row] = trapezoid(np.abs(e), t, axis=1)
            out["peak_pressure"][row] = np.max(batch.signal("P")[:, later], axis=1)
            out["stable"][row] = (np.array([f is None for f in batch.errors])
                                  & (out["rms_error"][row] < 5e-3) & (at_limit < 0.05))
    return out
