r"""Scoring a controller on a rig over a set of uncertain plants, as :mod:`pmctl.tuning` does.

Three settings say what is scored, and :func:`evaluate` scores one set of
parameter values with them:

* :class:`Rig`: the ideal rig (the paper's loop: pressure acts at once, the
  controller runs continuously, exact sensing) or a realistic one with a
  :func:`~pmctl.pressure_valve`, a controller sampled every ``Ts``
  (:func:`~pmctl.sampled.simulate_sampled`) and a
  :func:`~pmctl.sampled.position_sensor`; :data:`REALISTIC_RIG` is a 30 ms
  valve, 10 ms sampling, 10 um quantisation and 30 um noise;
* :class:`PlantSet`: a seeded Monte Carlo set of muscles, every Table 1
  coefficient scaled by its own uniform factor in [1 - u, 1 + u]
  (:func:`~pmctl.studies.draw_plants`), with friction, and the statistic
  that sums the plants up (mean, median, max or a percentile);
* :class:`Objective`: a tracking metric along eq. 54, optionally plus a
  weight times the RMS pressure rate (valve wear).

Per plant i the score is

.. math::

    J_i = E_i + w \sqrt{\frac{1}{n-1}\sum_k \left(\frac{P_{k+1} - P_k}
    {t_{k+1} - t_k}\right)^2}

with E_i the chosen error metric (RMS error by default) and P the muscle
pressure on the output grid (the valve's pressure on a rig with a valve).
The set's score is the statistic of the J_i.

Runs: an ideal rig with one plant is one :func:`~pmctl.simulate` run; with
several plants one stacked :func:`~pmctl.batch.simulate_batch` run (members
within about 4e-7 m of their single runs). A sampled rig runs
:func:`~pmctl.sampled.simulate_sampled` once per plant, each plant with its
own sensor seed ``sensor_seed + i``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .friction import friction
from .loops import CONTROLLERS, closed_loop, controller_blocks
from .metrics import metric_arrays, window
from .plant import muscle_plant
from .sampled import position_sensor, simulate_sampled
from .simulate import simulate
from .studies import draw_plants
from .valve import pressure_valve

__all__ = ["IDEAL_RIG", "REALISTIC_RIG", "Objective", "PlantScores", "PlantSet", "Rig",
           "evaluate", "rig_loop"]

_ERRORS = ("rms_error", "ise", "iae", "max_abs_error")


def _check(what, value, unit, *, positive=False, optional=False):
    if optional and value is None:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number) or number < 0 or (positive and number == 0):
        raise ValueError(f"{what} must be a finite number {'>' if positive else '>='} 0 {unit}"
                         f"{' or None' if optional else ''}, got {value!r}")
    return number


@dataclass(frozen=True)
class Rig:
    """What stands between the controller and the muscle: valve, sampling, sensor, limits.

    Parameters
    ----------
    valve_tau : float or None, default None
        Time constant of a :func:`~pmctl.pressure_valve` [s], > 0; None: the
        pressure acts at once.
    Ts : float or None, default None
        Sample period of the controller and observer [s], > 0; None: they
        run in continuous time.
    resolution : float, default 0.0
        Quantisation step of the position sensor [m], >= 0 (sampled rigs).
    noise : float, default 0.0
        Standard deviation of the position noise [m], >= 0 (sampled rigs).
    velocity_tau : float, default 0.005
        Filter time constant of the sensor's velocity [s], >= 0.
    P_min, P_max : float, default 0 and 600e3
        Pressure range of the controller and the valve [Pa].
    sensor_seed : int, default 0
        Noise seed of plant 0; plant i uses ``sensor_seed + i``.
    """

    valve_tau: float | None = None
    Ts: float | None = None
    resolution: float = 0.0
    noise: float = 0.0
    velocity_tau: float = 0.005
    P_min: float = 0.0
    P_max: float = 600e3
    sensor_seed: int = 0

    def __post_init__(self):
        _check("rig valve_tau", self.valve_tau, "s", positive=True, optional=True)
        _check("rig sample period Ts", self.Ts, "s", positive=True, optional=True)
        for what, value in (("resolution", self.resolution), ("noise", self.noise)):
            _check(f"rig sensor {what}", value, "m")
        _check("rig velocity_tau", self.velocity_tau, "s")
        if not 0.0 <= _check("rig P_min", self.P_min, "Pa") < _check("rig P_max", self.P_max,
                                                                      "Pa"):
            raise ValueError(f"rig pressure limits must satisfy 0 <= P_min < P_max Pa, got "
                             f"{self.P_min!r} and {self.P_max!r}")
        if self.Ts is None and (self.resolution or self.noise):
            raise ValueError("a rig with a position sensor (resolution or noise > 0) needs a "
                             "sample period Ts > 0 s")

    @property
    def sampled(self) -> bool:
        """Whether the controller runs at samples (``Ts`` given)."""
        return self.Ts is not None


#: The paper's loop: no valve, continuous controller, exact sensing, 0-600 kPa.
IDEAL_RIG = Rig()
#: A rig as in notebook 09: 30 ms valve, 10 ms sampling, 10 um quantisation, 30 um noise.
REALISTIC_RIG = Rig(valve_tau=0.03, Ts=0.01, resolution=1e-5, noise=30e-6)


def as_rig(rig) -> Rig:
    """A :class:`Rig` from ``"ideal"``, ``"realistic"``, a mapping of its fields or a Rig."""
    if isinstance(rig, Rig):
        return rig
    if isinstance(rig, str):
        named = {"ideal": IDEAL_RIG, "realistic": REALISTIC_RIG}
        if rig not in named:
            raise ValueError(f"rig must be 'ideal', 'realistic', a Rig or a mapping, got {rig!r}")
        return named[rig]
    if isinstance(rig, Mapping):
        return Rig(**rig)
    raise ValueError(f"rig must be 'ideal', 'realistic', a Rig or a mapping, got {rig!r}")


@dataclass(frozen=True)
class PlantSet:
    """A seeded Monte Carlo set of muscles with friction, and the statistic over them.

    Parameters
    ----------
    n : int, default 50
        Number of plants, >= 1.
    uncertainty : float, default 0.1
        Every Table 1 coefficient of a plant is the nominal one times a factor
        uniform in [1 - u, 1 + u], 0 <= u < 1; 0 with n = 1 is the nominal plant.
    seed : int, default 0
        Seed of the draws (:func:`~pmctl.studies.draw_plants`).
    statistic : str, default "mean"
        ``"mean"``, ``"median"``, ``"max"`` or ``"pNN"`` (the NN-th
        percentile, for example ``"p90"`` for a robust design).
    coeffs : str, default "C"
        Nominal coefficient set: of the controller, and the centre of the draws.
    mass : float, default 3.0
        Mass [kg] of every plant, known to the controller.
    coulomb : float, default 10.0
        Coulomb friction [N] (the paper's section 5).
    viscous : float, default 0.0
        Viscous friction [N s/m].
    """

    n: int = 50
    uncertainty: float = 0.1
    seed: int = 0
    statistic: str = "mean"
    coeffs: str = "C"
    mass: float = 3.0
    coulomb: float = 10.0
    viscous: float = 0.0
    _members: dict = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "_members", draw_plants(self.n, self.uncertainty, self.seed,
                                                         self.coeffs))
        self.summarise(np.zeros(1))          # checks the statistic's name

    def members(self) -> dict:
        """The plants as ``{"plant.F0": array of n, ...}`` [SI units], the same at every call."""
        return {k: v.copy() for k, v in self._members.items()}

    def summarise(self, scores):
        """The statistic of per-plant ``scores`` (a float)."""
        scores = np.asarray(scores, dtype=float)
        if self.statistic == "mean":
            return float(np.mean(scores))
        if self.statistic == "median":
            return float(np.median(scores))
        if self.statistic == "max":
            return float(np.max(scores))
        found = re.fullmatch(r"p(\d+(\.\d+)?)", str(self.statistic))
        if found and 0.0 <= float(found.group(1)) <= 100.0:
            return float(np.percentile(scores, float(found.group(1))))
        raise ValueError(f"plant statistic must be 'mean', 'median', 'max' or 'pNN' with NN in "
                         f"0-100 (e.g. 'p90'), got {self.statistic!r}")


def as_plants(plants) -> PlantSet:
    """A :class:`PlantSet` from ``"nominal"``, a mapping of its fields or a PlantSet."""
    if isinstance(plants, PlantSet):
        return plants
    if plants == "nominal":
        return PlantSet(n=1, uncertainty=0.0)
    if isinstance(plants, Mapping):
        return PlantSet(**plants)
    raise ValueError(f"plants must be 'nominal', a PlantSet or a mapping, got {plants!r}")


@dataclass(frozen=True)
class Objective:
    """What one plant's run scores: a tracking metric along eq. 54, plus pressure-rate wear.

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s], > 0.
    t_from : float, default 0.0
        Start of the scored window [s].
    error : {"rms_error", "ise", "iae", "max_abs_error"}, default "rms_error"
        Tracking metric of :func:`~pmctl.metrics` [m, m^2 s, m s, m].
    pressure_rate_weight : float, default 0.0
        Weight w >= 0 of the RMS pressure rate, in the error's unit per Pa/s
        (m s/Pa for the RMS error): 1e-9 m s/Pa counts 1 MPa/s as 1 mm.
    """

    T: float = 10.0
    t_from: float = 0.0
    error: str = "rms_error"
    pressure_rate_weight: float = 0.0

    def __post_init__(self):
        _check("objective T", self.T, "s", positive=True)
        _check("objective t_from", self.t_from, "s")
        if self.t_from >= self.T:
            raise ValueError(f"objective t_from must be below T = {self.T!r} s, got "
                             f"{self.t_from!r}")
        if self.error not in _ERRORS:
            raise ValueError(f"objective error must be one of {', '.join(_ERRORS)}, got "
                             f"{self.error!r}")
        _check("objective pressure_rate_weight", self.pressure_rate_weight, "(unit of error) s/Pa")


def as_objective(objective) -> Objective:
    """An :class:`Objective` from a mapping of its fields or an Objective."""
    if isinstance(objective, Objective):
        return objective
    if isinstance(objective, Mapping):
        return Objective(**objective)
    raise ValueError(f"objective must be an Objective or a mapping, got {objective!r}")


@dataclass
class PlantScores:
    """Per-plant results of :func:`evaluate` (arrays of n, NaN for a failed plant).

    Parameters
    ----------
    score : numpy.ndarray
        J_i, the error metric plus the weighted RMS pressure rate.
    error : numpy.ndarray
        The objective's error metric [m, m^2 s or m s].
    rms_pressure_rate : numpy.ndarray
        RMS of the sample-to-sample pressure rate [Pa/s].
    max_pressure_rate : numpy.ndarray
        Largest sample-to-sample pressure rate, in magnitude [Pa/s].
    failures : list
        None for a plant that ran, else why it failed.
    """

    score: np.ndarray
    error: np.ndarray
    rms_pressure_rate: np.ndarray
    max_pressure_rate: np.ndarray
    failures: list

    @property
    def failed(self) -> bool:
        """Whether any plant failed."""
        return any(f is not None for f in self.failures)


def rig_loop(controller, rig="ideal", plants="nominal", *, disturbance=None, reference=None):
    """The loop a controller is scored in: nominal muscle and friction, the rig's valve.

    Parameters
    ----------
    controller : str
        One of :data:`~pmctl.CONTROLLERS`, built by
        :func:`~pmctl.controller_blocks` on the plant set's nominal
        coefficients and mass.
    rig : str, mapping or Rig, default "ideal"
        The rig; its valve (if any) sits between controller and muscle.
    plants : str, mapping or PlantSet, default "nominal"
        Gives the nominal set, the mass and the friction.
    disturbance : control.NonlinearIOSystem, optional
        Another disturbance block instead of the plant set's friction.
    reference : control.NonlinearIOSystem, optional
        Another reference instead of eq. 54.

    Returns
    -------
    control.InterconnectedSystem
        The loop of :func:`~pmctl.closed_loop` with reference eq. 54; each
        plant is a set of ``plant.*`` overrides of its params.

    Examples
    --------
    >>> from pmctl.evaluation import rig_loop
    >>> rig_loop("adrc", "realistic").output_labels[-2:]
    ['P_cmd', 'P_dot']
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got "
                         f"{controller!r}")
    rig, plants = as_rig(rig), as_plants(plants)
    block, observer = controller_blocks(controller, plants.coeffs, M=plants.mass)
    valve = (None if rig.valve_tau is None else
             pressure_valve(rig.valve_tau, P_min=rig.P_min, P_max=rig.P_max))
    if disturbance is None:
        disturbance = friction(plants.coulomb, plants.viscous)
    return closed_loop(block, observer=observer, plant=muscle_plant(plants.coeffs, M=plants.mass),
                       disturbance=disturbance, reference=reference, valve=valve)


def _limits(loop, rig):
    """Pressure-limit overrides of the loop's controller for the rig."""
    names = [b.name for b in loop.syslist
             if getattr(getattr(b, "pmctl_block", None), "role", None) == "controller"]
    return {f"{n}.{k}": v for n in names for k, v in (("P_min", rig.P_min),
                                                      ("P_max", rig.P_max))}


def _continuous(loop, params, members, T):
    """(t, e of shape (n, nt), P (n, nt), failures) of a continuous rig, one run or a batch."""
    n = len(next(iter(members.values())))
    if n == 1:
        try:
            resp = simulate(loop, T=T, params={**params, **{k: float(v[0])
                                                            for k, v in members.items()}})
        except (ValueError, ArithmeticError) as exc:
            return None, None, None, [str(exc).splitlines()[0]]
        return resp.time, resp.outputs[[loop.output_labels.index("e")]], resp.outputs[
            [loop.output_labels.index("P")]], [None]
    return _batch(loop, params, members, T)


def _batch(loop, params, members, T):
    from .batch import simulate_batch  # noqa: PLC0415 - keeps the import of pmctl light

    n = len(next(iter(members.values())))
    try:
        batch = simulate_batch(loop, {**params, **members}, T=T)
    except (ValueError, ArithmeticError) as exc:
        if n == 1:
            return None, None, None, [str(exc).splitlines()[0]]
        half = n // 2              # a block that raised: find the member by halving
        parts = [_batch(loop, params, {k: v[s] for k, v in members.items()}, T)
                 for s in (slice(None, half), slice(half, None))]
        t = next((p[0] for p in parts if p[0] is not None), None)
        if t is None:
            return None, None, None, parts[0][3] + parts[1][3]
        shape = (t.size,)
        e = np.vstack([p[1] if p[1] is not None else np.full((len(p[3]), *shape), np.nan)
                       for p in parts])
        P = np.vstack([p[2] if p[2] is not None else np.full((len(p[3]), *shape), np.nan)
                       for p in parts])
        return t, e, P, parts[0][3] + parts[1][3]
    return batch.time, batch.signal("e"), batch.signal("P"), list(batch.errors)


def run_sampled_members(loop, params, members, rig, T):
    """(t, e (n, nt), P (n, nt), failures) of every plant on a sampled rig, one run each.

    The one place that runs sampled plants; a sampled batch can replace the loop.
    """
    n = len(next(iter(members.values())))
    t, e, P, failures = None, [], [], []
    for i in range(n):
        sensor = (position_sensor(rig.resolution, rig.noise, rig.velocity_tau,
                                  seed=rig.sensor_seed + i) if rig.resolution or rig.noise
                  else None)
        try:
            resp = simulate_sampled(loop, T=T, Ts=rig.Ts, sensor=sensor, params={
                **params, **{k: float(v[i]) for k, v in members.items()}})
        except (ValueError, ArithmeticError) as exc:
            failures.append(str(exc).splitlines()[0])
            e.append(None)
            P.append(None)
            continue
        t = resp.time
        e.append(resp.outputs[loop.output_labels.index("e")])
        P.append(resp.outputs[loop.output_labels.index("P")])
        failures.append(None)
    if t is None:
        return None, None, None, failures
    nan = np.full(t.size, np.nan)
    return (t, np.vstack([nan if x is None else x for x in e]),
            np.vstack([nan if x is None else x for x in P]), failures)


def evaluate(loop, params, *, rig="ideal", plants="nominal", objective=None):
    """Score one set of parameter values on every plant of a set.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        The loop, from :func:`rig_loop` with the same ``rig`` and ``plants``.
    params : mapping
        Overrides shared by all plants (gains: ``{"pbc.eta_gain": 80.0}``).
    rig : str, mapping or Rig, default "ideal"
        Where the loop runs (see :class:`Rig`).
    plants : str, mapping or PlantSet, default "nominal"
        The plants (see :class:`PlantSet`).
    objective : mapping or Objective, optional
        What a run scores; default :class:`Objective` ().

    Returns
    -------
    PlantScores
        Per-plant score, error metric and pressure rates; ``plants.summarise(
        result.score)`` is the set's score.

    Examples
    --------
    >>> from pmctl.evaluation import evaluate, rig_loop
    >>> scores = evaluate(rig_loop("smc"), {"smc.switching_gain": 40.0}, objective={"T": 1.0})
    >>> scores.score.shape, scores.failed
    ((1,), False)
    """
    rig, plants = as_rig(rig), as_plants(plants)
    objective = Objective() if objective is None else as_objective(objective)
    params = {**_limits(loop, rig), **params}
    members = plants.members()
    if rig.sampled:
        t, e, P, failures = run_sampled_members(loop, params, members, rig, objective.T)
    else:
        t, e, P, failures = _continuous(loop, params, members, objective.T)
    n = plants.n
    if t is None:
        nan = np.full(n, np.nan)
        return PlantScores(nan, nan.copy(), nan.copy(), nan.copy(), failures)
    keep = window(t, objective.t_from)
    t, e, P = t[keep], e[:, keep], P[:, keep]
    # one plant at a time, so that a plant's numbers do not depend on the array's shape
    error = np.array([metric_arrays(t, e[i], P[i])[objective.error] for i in range(n)])
    rates = [np.diff(P[i]) / np.diff(t) for i in range(n)]
    rms_rate = np.array([np.sqrt(np.mean(r**2)) for r in rates])
    max_rate = np.array([np.max(np.abs(r)) for r in rates])
    score = error + objective.pressure_rate_weight * rms_rate if objective.pressure_rate_weight \
        else error.copy()
    bad = ~(np.isfinite(score) & np.isfinite(max_rate))
    failures = [f if f is not None or not b else "non-finite result" for f, b in
                zip(failures, bad, strict=True)]
    score[bad] = np.nan
    return PlantScores(score, error, rms_rate, max_rate, failures)
