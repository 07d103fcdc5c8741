"""What the tuner's page shows, as plain data: its settings and the sliders of a controller.

Everything here is independent of Panel, so that the tuner's logic is tested without a
browser. :class:`TunerSettings` holds every choice of the page (controller, muscle,
mass, friction, reference, rig options incl. a pneumatic drive, gains) and round-trips
through JSON;
:func:`gain_sliders` turns the design gains that a controller's blocks declare
(``block.pmctl_block.gains``, each with its ``Bound``) into slider
descriptions, so that a controller added to :data:`pmctl.CONTROLLERS` gets its sliders
without any change here.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from ..blocks import loops
from ..blocks.chamber import CHAMBER_DEFAULTS
from ..blocks.pressure_loop import PRESSURE_GAINS
from ..blocks.proportional_valve import VALVE_DEFAULTS
from ..model.coefficients import TABLE1
from ..model.files import coefficients_argument
from ..model.pneumatics import P_ATM, sonic_conductance

__all__ = ["DRIVE_FLOW", "FRICTION_MODELS", "SAME_AS_PLANT", "GainSlider", "TunerSettings",
           "gain_sliders", "slider_range", "valve_conductance"]

#: Friction models the page offers: name -> what it is (the block factory it calls).
FRICTION_MODELS = {
    "coulomb": "Coulomb + viscous, tanh-smoothed (pmctl.friction)",
    "stribeck": "Stribeck, static level 1.5 x Coulomb (pmctl.stribeck_friction)",
    "lugre": "LuGre bristle model, static level 1.5 x Coulomb (pmctl.lugre_friction)",
}

#: Static (breakaway) level of the Stribeck and LuGre models as a multiple of the
#: Coulomb level: the ratio of those blocks' defaults (15 N over 10 N).
STATIC_RATIO = 1.5

#: A slider over a range of at least this ratio (two decades) moves on a log scale.
LOG_RATIO = 100.0

#: Without an upper bound, a gain's slider spans its default value divided and
#: multiplied by this factor (clipped to the gain's bound).
SPAN = 100.0

JSON_FORMAT = ("pmctl.tuner", 1)

#: ``TunerSettings.model`` that stands for the plant's own coefficient set.
SAME_AS_PLANT = "plant"

#: Standard nominal flow [m^3/s] of the drive's default valve, a Festo MPYE-5-1/8-HF
#: (datasheet: 700 l/min from 6 to 5 bar gauge); :func:`valve_conductance` turns it into
#: the default valve's sonic conductance.
DRIVE_FLOW = 700.0 / 60000.0

#: Pressures [Pa, absolute] of a datasheet's nominal flow: 6 bar gauge upstream, 5 downstream.
_NOMINAL_PRESSURES = (600e3 + P_ATM, 500e3 + P_ATM)


def valve_conductance(flow):
    """Sonic conductance C [m^3/(s Pa)] of a valve of standard nominal flow ``flow`` [m^3/s].

    ISO 6358 with the drive's critical pressure ratio b (0.3), the flow measured from 6 to
    5 bar gauge, as :func:`pmctl.proportional_valve` converts its datasheet value.

    Parameters
    ----------
    flow : float
        Standard nominal flow [m^3/s] (700 l/min is about 0.01167 m^3/s), > 0.

    Returns
    -------
    float
        The sonic conductance C [m^3/(s Pa)].

    Examples
    --------
    >>> from pmctl.app.settings import DRIVE_FLOW, valve_conductance
    >>> from pmctl.blocks.proportional_valve import VALVE_DEFAULTS
    >>> valve_conductance(DRIVE_FLOW) == VALVE_DEFAULTS["C"]
    True
    """
    return float(sonic_conductance(flow, VALVE_DEFAULTS["b"], *_NOMINAL_PRESSURES))


#: The drive's number settings: (name, what, unit, lower bound open?) with the bound of
#: its block (P_supply, V0 > 0; kp, ki >= 0) and the flow > 0 (so that C > 0).
_DRIVE_NUMBERS = (("drive_supply", "the drive's supply gauge pressure", "Pa", True),
                  ("drive_flow", "the drive's valve nominal flow", "m^3/s", True),
                  ("drive_V0", "the drive's chamber volume V0", "m^3", True),
                  ("drive_kp", "the drive's inner-loop gain kp", "1/s", False),
                  ("drive_ki", "the drive's inner-loop gain ki", "1/s^2", False),
                  ("drive_Ts", "the drive's inner-loop sample period", "s", False))


@dataclass
class TunerSettings:
    """Every choice of the tuner's page, in SI units.

    Parameters
    ----------
    controller : str, default "pbcndo"
        One of :data:`pmctl.CONTROLLERS`.
    plant : str, default "C2"
        Coefficient set of the simulated muscle: ``"C"``, ``"C1"``, ``"C2"`` or
        the path of a coefficient file (:func:`pmctl.load_coefficients`).
    model : str, default "C"
        Nominal coefficient set of the controller and observer, as ``plant``, or
        ``"plant"`` (:data:`SAME_AS_PLANT`): the plant's set, whichever it is.
    mass : float, default 3.0
        Mass M [kg], > 0, of the plant.
    model_mass : float or None, default None
        Nominal mass M [kg], > 0, of the controller and observer; None: the plant's
        ``mass`` (no mismatch).
    friction : str, default "coulomb"
        ``"coulomb"`` (pmctl.friction), ``"stribeck"`` or ``"lugre"`` (``FRICTION_MODELS``).
    coulomb : float, default 10.0
        Coulomb friction level [N], >= 0 (> 0 for LuGre).
    viscous : float, default 0.0
        Viscous friction coefficient [N s/m], >= 0.
    offset, amplitude : float, default 0.023, 0.015
        Offset and amplitude [m] of the eq. 54 sine reference.
    valve_tau : float, default 0.0
        Time constant of a pressure valve between controller and muscle [s], >= 0;
        0: no valve.
    Ts : float, default 0.0
        Sample period of controller and observer [s], >= 0; 0: continuous time.
    sensor_resolution, sensor_noise : float, default 0.0
        Quantisation step and noise standard deviation [m], >= 0, of a position
        sensor read at the samples (only with ``Ts > 0``); both 0: no sensor.
    T : float, default 10.0
        Simulated time [s], > 0.
    drive : bool, default False
        Whether the pressure reaches the muscle through a pneumatic drive
        (:func:`pmctl.pneumatic_drive`: a proportional valve's flow into the muscle's
        chamber, under an inner pressure loop) instead of directly; exclusive with
        ``valve_tau > 0``. The drive's pressure controller is built for its valve and
        chamber (their sonic conductance, supply pressure and the volume at 25 mm).
    drive_supply : float, default 600e3
        Supply gauge pressure [Pa], > 0, of the drive's valve.
    drive_flow : float, default 700 / 60000
        Standard nominal flow [m^3/s] of the drive's valve (datasheet value from 6 to 5 bar
        gauge), > 0; the valve's sonic conductance is :func:`valve_conductance` of it.
        The default is the Festo MPYE-5-1/8-HF's 700 l/min, :func:`pmctl.proportional_valve`'s.
    drive_V0 : float, optional
        Volume [m^3], > 0, of the drive's chamber at zero contraction, the tubing's dead
        volume included; by default about 9.111e-5, :func:`pmctl.muscle_chamber`'s.
    drive_kp, drive_ki : float, default 200.0, 1e4
        Gains kp [1/s] and ki [1/s^2], >= 0, of the drive's pressure controller.
    drive_Ts : float, default 0.0
        Sample period [s], >= 0, of the drive's pressure controller in a sampled run
        (``simulate_sampled(..., Ts_inner=)``; Ts a whole multiple of it); 0: the inner
        loop runs in continuous time.
    gains : dict
        Gain overrides ``{"<block>.<gain>": value}`` applied as run-time
        parameters; a gain not listed keeps its block's default.

    Notes
    -----
    The loop these settings build is that of :func:`pmctl.closed_loop`, simulated
    with :func:`pmctl.simulate` (continuous) or
    :func:`pmctl.simulate_sampled` (``Ts > 0``).

    Examples
    --------
    >>> from pmctl.app import TunerSettings
    >>> s = TunerSettings(controller="pbc", gains={"pbc.eta_gain": 500.0})
    >>> TunerSettings.from_json(s.to_json()) == s
    True
    """

    controller: str = "pbcndo"
    plant: str = "C2"
    model: str = "C"
    mass: float = 3.0
    model_mass: float | None = None
    friction: str = "coulomb"
    coulomb: float = 10.0
    viscous: float = 0.0
    offset: float = 0.023
    amplitude: float = 0.015
    valve_tau: float = 0.0
    Ts: float = 0.0
    sensor_resolution: float = 0.0
    sensor_noise: float = 0.0
    T: float = 10.0
    drive: bool = False
    drive_supply: float = VALVE_DEFAULTS["P_supply"]
    drive_flow: float = DRIVE_FLOW
    drive_V0: float = CHAMBER_DEFAULTS["V0"]
    drive_kp: float = PRESSURE_GAINS["kp"]
    drive_ki: float = PRESSURE_GAINS["ki"]
    drive_Ts: float = 0.0
    gains: dict = field(default_factory=dict)

    def check(self):
        """Raise ValueError for a choice the page's own options do not allow.

        Returns
        -------
        TunerSettings
            ``self``, for chaining. The blocks check their own parameters
            (mass, friction levels, gains) when the loop is built.
        """
        if self.controller not in loops.CONTROLLERS:   # read now: the registry may grow
            raise ValueError(f"controller must be one of {', '.join(loops.CONTROLLERS)}, "
                             f"got {self.controller!r}")
        if self.friction not in FRICTION_MODELS:
            raise ValueError(f"friction model must be one of {', '.join(FRICTION_MODELS)}, "
                             f"got {self.friction!r}")
        for name, unit, low_open in (("T", "s", True), ("valve_tau", "s", False),
                                     ("Ts", "s", False), ("sensor_resolution", "m", False),
                                     ("sensor_noise", "m", False)):
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and math.isfinite(value) and (
                value > 0 if low_open else value >= 0)
            if not ok:
                raise ValueError(f"{name} must be a finite number {'>' if low_open else '>='} "
                                 f"0 {unit}, got {value!r}")
        if self.Ts == 0 and (self.sensor_resolution or self.sensor_noise):
            raise ValueError("a position sensor (resolution or noise > 0 m) is read at the "
                             "samples: it needs a sample period Ts > 0 s")
        if self.model_mass is not None and not (
                isinstance(self.model_mass, (int, float)) and not isinstance(self.model_mass, bool)
                and math.isfinite(self.model_mass) and self.model_mass > 0):
            raise ValueError("model_mass (the controller's nominal mass M) must be a finite "
                             f"number > 0 kg or None (the plant's mass), got {self.model_mass!r}")
        if not isinstance(self.drive, bool):
            raise ValueError(f"drive must be true or false, got {self.drive!r}")
        for name, what, unit, low_open in _DRIVE_NUMBERS:
            value = getattr(self, name)
            ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                  and math.isfinite(value) and (value > 0 if low_open else value >= 0))
            if not ok:
                raise ValueError(f"{name} ({what}) must be a finite number "
                                 f"{'>' if low_open else '>='} 0 {unit}, got {value!r}")
        if self.drive and self.valve_tau > 0:
            raise ValueError("the pneumatic drive and the valve lag are two models of the "
                             "pressure between controller and muscle: set valve_tau to 0 s "
                             "to use the drive")
        if self.drive_Ts > 0 and not (self.drive and self.sampled):
            raise ValueError("an inner-loop sample period drive_Ts > 0 s needs the pneumatic "
                             "drive and a sample period Ts > 0 s")
        return self

    @property
    def controller_mass(self):
        """The controller's and observer's nominal mass M [kg] (float)."""
        return self.mass if self.model_mass is None else float(self.model_mass)

    @property
    def controller_model(self):
        """The controller's and observer's coefficient set: ``model``, or the plant's (str)."""
        return self.plant if self.model == SAME_AS_PLANT else self.model

    @property
    def sampled(self):
        """Whether controller and observer run at the sample period ``Ts`` (bool)."""
        return self.Ts > 0

    @property
    def has_sensor(self):
        """Whether a position sensor is read at the samples (bool)."""
        return self.sampled and bool(self.sensor_resolution or self.sensor_noise)

    def to_json(self):
        """The settings as a JSON document (str), readable by :meth:`from_json`.

        Returns
        -------
        str
            ``{"format": "pmctl.tuner", "version": 1, "settings": {...}}``.
        """
        return json.dumps({"format": JSON_FORMAT[0], "version": JSON_FORMAT[1],
                           "settings": dataclasses.asdict(self)}, indent=2)

    @classmethod
    def from_json(cls, text):
        """Settings from a document written by :meth:`to_json`.

        Parameters
        ----------
        text : str
            The JSON text.

        Returns
        -------
        TunerSettings
            The settings (checked with :meth:`check`).
        """
        try:
            document = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"tuner settings: not valid JSON ({exc.msg})") from None
        if not isinstance(document, dict) or (document.get("format"),
                                              document.get("version")) != JSON_FORMAT:
            raise ValueError(f"tuner settings: expected format {JSON_FORMAT[0]!r}, "
                             f"version {JSON_FORMAT[1]}")
        values = dict(document.get("settings", {}))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"tuner settings: unknown setting {unknown[0]!r}")
        return cls(**values).check()


@lru_cache(maxsize=16)
def _coefficients_cached(text, mtime):
    return coefficients_argument(text, "coefficient set")


def coefficients(text):
    """A Table 1 preset name as it is, or a coefficient file loaded (kept while unchanged)."""
    if text in TABLE1:
        return text
    path = Path(text)
    mtime = path.stat().st_mtime_ns if path.is_file() else None
    return _coefficients_cached(text, mtime)


@dataclass(frozen=True)
class GainSlider:
    """A slider for one design gain of a controller or observer block.

    Parameters
    ----------
    key : str
        Run-time parameter key, ``"<block>.<gain>"``.
    what : str
        What the gain is (from its bound).
    unit : str
        Its unit.
    value : float
        The block's default value.
    start, end : float
        Range of the slider, in the gain's unit.
    log : bool
        Whether the slider moves on a log scale (the range spans two decades or more).
    bound : Bound, optional
        The gain's valid range, as its block declares it (``block.pmctl_block.bounds``).
    """

    key: str
    what: str
    unit: str
    value: float
    start: float
    end: float
    log: bool
    bound: object = field(default=None, compare=False)

    @property
    def label(self):
        """Slider label: the gain's name and unit (str)."""
        name = self.key.rpartition(".")[2]
        return f"{name} [{self.unit}]" if self.unit else name


def slider_range(bound, default):
    """Range and scale of a slider for a gain with valid range ``bound`` and default value.

    Parameters
    ----------
    bound : object
        The gain's valid range: a ``Bound`` of ``block.pmctl_block.bounds``, with
        attributes ``lower`` and ``upper`` (None when open-ended).
    default : float
        Its default value.

    Returns
    -------
    start, end : float
        The slider's range: the bound's when both its ends are finite, else the default
        divided and multiplied by 100 (``SPAN``), clipped to the bound; for a
        default <= 0, one unit either side of it, clipped to the bound.
    log : bool
        True when start > 0 and end / start >= 100 (``LOG_RATIO``).

    Examples
    --------
    >>> from pmctl.blocks._block import Bound
    >>> from pmctl.app import slider_range
    >>> slider_range(Bound("damping injection gain", "N s/m", lower=0.0), 50.0)
    (0.5, 5000.0, True)
    >>> slider_range(Bound("weight", "", lower=0.0, upper=2.0), 1.0)
    (0.0, 2.0, False)
    """
    low, high = bound.lower, bound.upper
    if low is not None and high is not None:
        start, end = float(low), float(high)
    elif default > 0:
        start, end = default / SPAN, default * SPAN
        start = start if low is None else max(start, float(low))
        end = end if high is None else min(end, float(high))
    else:   # a default of 0 gives no scale: one unit either side, within the bound
        start = default - 1.0 if low is None else float(low)
        end = default + 1.0 if high is None else float(high)
    return start, end, bool(start > 0 and end / start >= LOG_RATIO)


def gain_sliders(controller, coeffs="C", *, M=3.0):
    """Sliders for the design gains of a controller and of its observer.

    Parameters
    ----------
    controller : str
        One of :data:`pmctl.CONTROLLERS`.
    coeffs : str or mapping, default "C"
        Nominal coefficient set the blocks are built on.
    M : float, default 3.0
        Nominal mass [kg], > 0.

    Returns
    -------
    list of GainSlider
        One per name in ``block.pmctl_block.gains`` of the blocks that
        :func:`pmctl.controller_blocks` returns, in that order, with the block's
        default value (``block.params``) and the range of :func:`slider_range`.

    Examples
    --------
    >>> from pmctl.app import gain_sliders
    >>> [(s.key, s.unit, s.log) for s in gain_sliders("pbcndo")][::3]
    [('pbc.eta_gain', 'N s/m', True), ('ndo.c2', 'N s/m', True)]
    """
    sliders = []
    for block in loops.controller_blocks(controller, coeffs, M=M):
        if block is None:
            continue
        info = block.pmctl_block
        for gain in info.gains:
            bound, key = info.bounds[gain], info.key(gain)
            value = float(block.params[key])
            start, end, log = slider_range(bound, value)
            sliders.append(GainSlider(key, bound.what, bound.unit, value, start, end, log,
                                      bound))
    return sliders
