r"""What a controller is scored with: the rig, the plant set, the objective, the constraints.

* :class:`Rig`: the ideal rig (the paper's loop: pressure acts at once, the
  controller runs continuously, exact sensing) or a realistic one with a
  :func:`~pmctl.pressure_valve`, a controller sampled every ``Ts``
  (:func:`~pmctl.simulate_sampled`) and a
  :func:`~pmctl.sim.sampled.position_sensor`; :data:`REALISTIC_RIG` is a 30 ms
  valve, 10 ms sampling, 10 um quantisation and 30 um noise;
* :class:`PlantSet`: a seeded Monte Carlo set of muscles, every Table 1
  coefficient scaled by its own uniform factor in [1 - u, 1 + u]
  (:func:`~pmctl.studies.draw_plants`), with friction, and the statistic
  that sums the plants up (mean, median, max or a percentile);
* :class:`Objective`: a tracking metric along eq. 54, optionally plus a
  weight times the RMS pressure rate (valve wear);
* :class:`Constraints`: a bandwidth cap on the linearised loop and a
  largest pressure rate, for :func:`~pmctl.studies.tuning.tune`.

Per plant i the score is

.. math::

    J_i = E_i + w \sqrt{\frac{1}{n-1}\sum_k \left(\frac{P_{k+1} - P_k}
    {t_{k+1} - t_k}\right)^2}

with E_i the chosen error metric (RMS error by default), w the weight and P
the muscle pressure on the output grid (the valve's pressure on a rig with a
valve); the set's score is the statistic of the J_i
(:func:`~pmctl.studies.evaluation.evaluate` computes them). Every setting is also
accepted as a mapping of its fields, and the rig and plants by name.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .montecarlo import draw_plants

__all__ = ["IDEAL_RIG", "REALISTIC_RIG", "Constraints", "Objective", "PlantSet", "Rig"]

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


@dataclass(frozen=True)
class Constraints:
    """Limits a tuned controller must meet.

    Parameters
    ----------
    max_pole : float or None, default 50.0
        Bandwidth cap [rad/s]: every pole of the linearised loop
        (:func:`~pmctl.studies.evaluation.loop_poles`) must have a magnitude at most
        this; None: no cap.
    max_pressure_rate : float or None, default None
        Largest pressure rate [Pa/s] allowed on any plant and sample; None: no limit.
    penalty : float, default 1.0
        Score of a candidate just beyond a limit; must exceed every feasible score.
    """

    max_pole: float | None = 50.0
    max_pressure_rate: float | None = None
    penalty: float = 1.0

    def __post_init__(self):
        for what, value in (("max_pole", self.max_pole),
                            ("max_pressure_rate", self.max_pressure_rate)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"constraint {what} must be a finite number > 0 or None, "
                                 f"got {value!r}")
        if not (math.isfinite(self.penalty) and self.penalty > 0):
            raise ValueError(f"constraint penalty must be a finite number > 0, got "
                             f"{self.penalty!r}")


def as_constraints(constraints) -> Constraints:
    """:class:`Constraints` from None (the defaults), a mapping of its fields or Constraints."""
    if constraints is None:
        return Constraints()
    if isinstance(constraints, Constraints):
        return constraints
    if isinstance(constraints, Mapping):
        return Constraints(**constraints)
    raise ValueError(f"constraints must be a Constraints or a mapping, got {constraints!r}")
