r"""One tuning procedure for every controller, and the PID baseline's gains from it.

:func:`tune` searches the gains of any controller of :data:`~pmctl.CONTROLLERS`
by the same procedure:

1. the loop is the controller on the nominal muscle of a
   :class:`~pmctl.studies.scoring.PlantSet`, on a :class:`~pmctl.studies.scoring.Rig`
   (ideal, or with valve, sampling and sensor), tracking eq. 54;
2. each parameter of ``space`` is searched between its bounds on a log10
   scale, by scipy's differential evolution (seeded, no final polish, one
   worker) or, from a start, by Nelder-Mead;
3. a candidate is first checked against the bandwidth cap: every pole of
   the loop linearised at rest at x = 23 mm, on the nominal plant without
   friction, in continuous time (with the rig's valve), must be slower than
   ``max_pole`` [rad/s] (:func:`~pmctl.studies.evaluation.loop_poles`);
4. then it runs on every plant (:func:`~pmctl.studies.evaluation.evaluate`); its
   score is the plant set's statistic of the per-plant objective; a largest
   pressure rate above ``max_pressure_rate`` [Pa/s] on any plant, or a
   failed plant, makes it infeasible.

An infeasible candidate scores ``penalty + ln(value / cap)`` (at least
``penalty``, more the further it is beyond the cap) and a failed one
``penalty + 10``, so that the optimiser moves back towards the feasible set;
``penalty`` must exceed every feasible score (1.0, for errors in metres).

The PID baseline (:func:`tune_pid`) is one use of it: minimum ISE of eq. 54
over 10 s on the nominal plant C with 10 N Coulomb friction on the ideal rig,
poles slower than 50 rad/s, Nelder-Mead from :data:`HAND_TUNED_PID`. In
continuous time a PID without noise or sampling only gets better with larger
gains, so the cap is what bounds the search: 50 rad/s is about a twelfth of
the sampling frequency of a controller at the paper's 10 ms (628 rad/s). It
is not generous to the PID: the default PBCNDO has an observer pole at
c2 / M = 200 rad/s.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import control as ct
import numpy as np
from scipy.optimize import differential_evolution, minimize

from ..blocks._block import _unknown_message, check_params
from ..blocks.friction import friction
from ..blocks.loops import closed_loop
from ..blocks.pid import TUNED_GAINS, pid_controller
from ..blocks.plant import muscle_plant
from ..blocks.reference import reference
from ..sim.simulate import rest_state
from .evaluation import X_OP, evaluate, loop_poles, rig_loop
from .scoring import (
    Constraints,
    Objective,
    PlantSet,
    as_constraints,
    as_objective,
    as_plants,
    as_rig,
)

__all__ = ["HAND_TUNED_PID", "TUNED_PID", "PIDTuning", "TuningResult", "pid_poles", "tune",
           "tune_pid"]

#: A moderate hand-tuned set [Pa/m, Pa/(m s), Pa s/m]: closed-loop poles well
#: inside the bandwidth limit, picked by trial without an optimiser.
HAND_TUNED_PID = {"kp": 3e6, "ki": 1e7, "kd": 5e4}

#: Result of :func:`tune_pid` with its defaults, started from :data:`HAND_TUNED_PID`
#: (101 simulations, about a minute here); stored so that figures need not re-tune. These
#: are also :func:`~pmctl.pid_controller`'s default gains.
TUNED_PID = TUNED_GAINS

_FAILED = 10.0                   # added to the penalty for a candidate whose run failed


@dataclass
class TuningResult:
    """Outcome of :func:`tune`.

    Parameters
    ----------
    gains : dict
        Best values of the searched parameters, keyed as ``space``.
    params : dict
        ``gains`` with the fixed values of ``space``: the overrides to run with.
    score : float
        Their score: the plant set's statistic of the per-plant objective.
    feasible : bool
        Whether they meet every constraint and ran on every plant.
    fastest_pole : float or None
        Magnitude of their fastest linearised pole [rad/s] (None without a cap).
    plant_scores : pmctl.studies.evaluation.PlantScores or None
        Their per-plant results (None if no candidate was simulated).
    history : list of dict
        Every evaluation in order: ``params``, ``score``, ``fastest_pole`` and
        ``status`` (``"ok"``, ``"pole cap"``, ``"pressure rate"`` or ``"failed: ..."``).
    simulations : int
        Candidates simulated (those within the bandwidth cap).
    message : str
        The optimiser's message.
    """

    gains: dict
    params: dict
    score: float
    feasible: bool
    fastest_pole: float | None
    plant_scores: object
    history: list = field(repr=False)
    simulations: int = 0
    message: str = ""


def _parse_space(loop, space):
    """Split ``space`` into searched {key: (low, high)} and fixed {key: value}."""
    if not isinstance(space, Mapping) or not space:
        raise ValueError("space must map parameter names ('pbc.eta_gain', ...) to (low, high) "
                         "bounds or fixed values")
    searched, fixed = {}, {}
    for key, value in space.items():
        if key not in loop.params:
            raise ValueError(_unknown_message(loop, key))
        if np.ndim(value) == 0:
            fixed[key] = float(value)
            continue
        low, high = (float(v) for v in value)
        if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low < high):
            raise ValueError(f"bounds of {key} must satisfy 0 < low < high (a log-scale "
                             f"search), got {value!r}")
        check_params(loop, {key: low})
        check_params(loop, {key: high})
        searched[key] = (low, high)
    if not searched:
        raise ValueError("space must give (low, high) bounds for at least one parameter")
    check_params(loop, fixed)
    return searched, fixed


def _start(x0, searched):
    """log10 of the start ``x0``, which must give every searched parameter inside its bounds."""
    if not isinstance(x0, Mapping) or set(x0) != set(searched):
        raise ValueError(f"x0 must give a value for each searched parameter "
                         f"({', '.join(searched)}), got {x0!r}")
    for key, (low, high) in searched.items():
        if not low <= float(x0[key]) <= high:
            raise ValueError(f"x0 of {key} must lie within its bounds [{low:g}, {high:g}], got "
                             f"{x0[key]!r}")
    return [math.log10(float(x0[k])) for k in searched]


def _seeded(seed):
    """Keyword that seeds differential_evolution: ``rng`` where scipy has it, else ``seed``."""
    name = "rng" if "rng" in inspect.signature(differential_evolution).parameters else "seed"
    return {name: np.random.default_rng(seed)}


def tune(controller, space, *, rig="ideal", plants=None, objective=None, constraints=None,
         seed=0, method="differential_evolution", x0=None, maxiter=30, popsize=10, tol=0.01):
    """Tune a controller's parameters by the one procedure of this module (module notes).

    Parameters
    ----------
    controller : str
        One of :data:`~pmctl.CONTROLLERS` (``"pbcndo"``, ``"pid"``, ``"smc"``, ...).
    space : mapping
        ``{"pbc.eta_gain": (low, high), "ndo.c2": (low, high), ...}``: bounds
        (0 < low < high, in the parameter's unit) of each searched parameter,
        searched on a log scale; a number instead of bounds holds that
        parameter fixed (``"pbc.slope": 5.0``).
    rig : str, mapping or pmctl.studies.scoring.Rig, default "ideal"
        ``"ideal"``, ``"realistic"`` (:data:`~pmctl.studies.scoring.REALISTIC_RIG`)
        or a :class:`~pmctl.studies.scoring.Rig` (or a mapping of its fields).
    plants : str, mapping or pmctl.studies.scoring.PlantSet, optional
        The plants and the statistic over them; default
        :class:`~pmctl.studies.scoring.PlantSet` () (50 plants, +/-10 %, mean);
        ``"nominal"``: the nominal plant alone.
    objective : mapping or pmctl.studies.scoring.Objective, optional
        The per-plant objective; default :class:`~pmctl.studies.scoring.Objective`
        () (RMS error over 10 s).
    constraints : mapping or pmctl.studies.scoring.Constraints, optional
        Default :class:`~pmctl.studies.scoring.Constraints` () (poles slower than 50 rad/s).
    seed : int, default 0
        Seed of differential evolution (the plants have their own seed).
    method : {"differential_evolution", "nelder-mead"}, default "differential_evolution"
        Optimiser over the log10 values.
    x0 : mapping, optional
        Start ``{key: value}`` of the searched parameters: a member of the
        first population, or the Nelder-Mead start (default the geometric
        centre of the bounds).
    maxiter : int, default 30
        Generations of differential evolution, or Nelder-Mead iterations.
    popsize : int, default 10
        Population size per searched parameter (differential evolution).
    tol : float, default 0.01
        Relative convergence tolerance of differential evolution.

    Returns
    -------
    TuningResult
        The best gains, their score, feasibility, fastest pole, per-plant
        results and the history of every evaluation.

    Examples
    --------
    >>> from pmctl.studies.tuning import tune
    >>> result = tune("pbc", {"pbc.eta_gain": (10.0, 1000.0)}, plants="nominal",
    ...               objective={"T": 0.5}, constraints={"max_pole": None}, maxiter=1,
    ...               popsize=3)
    >>> len(result.history), result.feasible      # 5 members (scipy's least), 2 generations
    (10, True)
    """
    rig = as_rig(rig)
    plants = PlantSet() if plants is None else as_plants(plants)
    objective = Objective() if objective is None else as_objective(objective)
    constraints = as_constraints(constraints)
    if method not in ("differential_evolution", "nelder-mead"):
        raise ValueError(f"method must be 'differential_evolution' or 'nelder-mead', got "
                         f"{method!r}")
    loop = rig_loop(controller, rig, plants)
    searched, fixed = _parse_space(loop, space)
    names = list(searched)
    bounds = [(math.log10(lo), math.log10(hi)) for lo, hi in searched.values()]
    history = []
    best = {"score": math.inf, "scores": None}
    penalty = constraints.penalty

    def objective_function(logs):
        values = dict(zip(names, (float(v) for v in 10.0 ** np.asarray(logs)), strict=True))
        params = {**fixed, **values}
        entry = {"params": values, "fastest_pole": None}
        history.append(entry)
        if constraints.max_pole is not None:
            fastest = float(np.max(np.abs(loop_poles(controller, params, rig=rig,
                                                     plants=plants))))
            entry["fastest_pole"] = fastest
            if fastest > constraints.max_pole:
                entry.update(score=penalty + math.log(fastest / constraints.max_pole),
                             status="pole cap")
                return entry["score"]
        scores = evaluate(loop, params, rig=rig, plants=plants, objective=objective,
                          isolate=False)
        if scores.failed:
            why = next(f for f in scores.failures if f is not None)
            entry.update(score=penalty + _FAILED, status=f"failed: {why}")
        elif (constraints.max_pressure_rate is not None
              and np.max(scores.max_pressure_rate) > constraints.max_pressure_rate):
            ratio = np.max(scores.max_pressure_rate) / constraints.max_pressure_rate
            entry.update(score=penalty + math.log(ratio), status="pressure rate")
        else:
            entry.update(score=plants.summarise(scores.score), status="ok")
        if entry["score"] < best["score"]:
            best.update(score=entry["score"], scores=scores)
        return entry["score"]

    start = None if x0 is None else _start(x0, searched)
    if method == "differential_evolution":
        found = differential_evolution(objective_function, bounds, maxiter=maxiter,
                                       popsize=popsize, tol=tol, polish=False, workers=1,
                                       x0=start, **_seeded(seed))
    else:
        start = [(lo + hi) / 2 for lo, hi in bounds] if start is None else start
        found = minimize(objective_function, start, method="Nelder-Mead", bounds=bounds,
                         options={"maxiter": maxiter, "xatol": 1e-3, "fatol": 1e-12})
    gains = {k: float(10.0 ** v) for k, v in zip(names, found.x, strict=True)}
    # the evaluation of the optimiser's best point: 10 ** x of one number and of an array
    # may differ in the last bit, so match within 1e-12 and report the values that ran
    entry = next((h for h in reversed(history)
                  if all(math.isclose(h["params"][k], v, rel_tol=1e-12) for k, v in gains.items())),
                 None)
    gains = gains if entry is None else dict(entry["params"])
    fastest = None if entry is None else entry["fastest_pole"]
    score = float(found.fun)
    return TuningResult(gains, {**fixed, **gains}, score,
                        entry is not None and entry["status"] == "ok", fastest,
                        best["scores"] if best["score"] == score else None, history,
                        sum(h["status"] != "pole cap" for h in history), str(found.message))


@dataclass(frozen=True)
class PIDTuning:
    """Outcome of :func:`tune_pid`: the gains, their ISE [m^2 s] and fastest pole [rad/s].

    Parameters
    ----------
    gains : dict
        Best gains found, ``{"kp": Pa/m, "ki": Pa/(m s), "kd": Pa s/m}``.
    ise : float
        Their integral of squared tracking error [m^2 s] over the horizon.
    fastest_pole : float
        Magnitude of their fastest linearised closed-loop pole [rad/s].
    evaluations : int
        Number of simulations the search ran.
    """

    gains: dict
    ise: float
    fastest_pole: float
    evaluations: int


def pid_poles(kp, ki, kd, *, coeffs="C", M=3.0, x_op=X_OP):
    """Poles [rad/s] of the PID loop linearised at rest at ``x_op``, without friction.

    Parameters
    ----------
    kp, ki, kd : float
        PID gains [Pa/m, Pa/(m s), Pa s/m].
    coeffs : str or mapping, default "C"
        Plant and feedforward coefficient set.
    M : float, default 3.0
        Mass [kg].
    x_op : float, default 0.023
        Operating contraction [m] (the centre of eq. 54).

    Returns
    -------
    numpy.ndarray
        Closed-loop poles from ``control.linearize`` of the loop
        :func:`~pmctl.closed_loop` builds, at rest with zero integrator.

    Examples
    --------
    >>> from pmctl.studies.tuning import HAND_TUNED_PID, pid_poles
    >>> bool(max(abs(pid_poles(**HAND_TUNED_PID))) < 50.0)
    True
    """
    loop = closed_loop(pid_controller(kp, ki, kd, coeffs=coeffs, M=M),
                       plant=muscle_plant(coeffs, M=M), disturbance=friction(0.0),
                       reference=reference(lambda t: (x_op, 0.0, 0.0)))
    x_eq = rest_state(loop)
    return ct.linearize(loop, x_eq, []).poles()


def tune_pid(start=None, *, T=10.0, max_pole=50.0, maxiter=80):
    """Tune the PID baseline by the documented procedure (module notes).

    Parameters
    ----------
    start : dict, optional
        Starting gains ``{"kp", "ki", "kd"}``; default :data:`HAND_TUNED_PID`.
    T : float, default 10.0
        Horizon of the ISE [s].
    max_pole : float, default 50.0
        Bandwidth limit [rad/s] on the linearised closed-loop poles.
    maxiter : int, default 80
        Nelder-Mead iterations.

    Returns
    -------
    PIDTuning
        Best gains found, their ISE [m^2 s], fastest pole [rad/s] and the
        number of simulations used.

    Notes
    -----
    This is :func:`tune` with ``rig="ideal"``, the nominal plant C with 10 N
    Coulomb friction, ``objective={"T": T, "error": "ise"}``,
    ``constraints={"max_pole": max_pole}`` and ``method="nelder-mead"`` from
    ``start``, over bounds (1e3 to 1e12) that the search does not reach.
    """
    start = dict(HAND_TUNED_PID if start is None else start)
    wide = (1e3, 1e12)
    result = tune("pid", dict.fromkeys(("pid.kp", "pid.ki", "pid.kd"), wide), rig="ideal",
                  plants=PlantSet(n=1, uncertainty=0.0, coulomb=10.0),
                  objective=Objective(T=T, error="ise"), constraints=Constraints(max_pole),
                  method="nelder-mead", x0={f"pid.{k}": v for k, v in start.items()},
                  maxiter=maxiter)
    gains = {k.partition(".")[2]: v for k, v in result.gains.items()}
    return PIDTuning(gains, result.score, result.fastest_pole, result.simulations)
