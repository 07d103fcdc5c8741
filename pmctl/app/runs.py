"""The tuner's simulations, without Panel: the loop its settings build, one run, and a runner.

:func:`build_loop` turns :class:`~pmctl.app.TunerSettings` into a loop of
:func:`pmctl.closed_loop`; :func:`run_settings` simulates it with
:func:`pmctl.simulate` (or :func:`pmctl.simulate_sampled`) and scores it with
:func:`pmctl.metrics`, returning a failure as a message instead of raising;
:class:`Runner` runs the latest requested settings in a background thread once the
requests have paused for a moment (debounce), so that a page that asks for runs never
waits for one.
"""

from __future__ import annotations

import copy
import math
import threading
import time
import traceback
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..blocks import loops
from ..blocks._limits import VALID_PRESSURE_RANGE
from ..blocks.chamber import CHAMBER_DEFAULTS, muscle_chamber
from ..blocks.drive import pneumatic_drive
from ..blocks.friction import friction
from ..blocks.friction_models import lugre_friction, stribeck_friction
from ..blocks.plant import muscle_plant
from ..blocks.pressure_loop import pressure_controller
from ..blocks.proportional_valve import proportional_valve
from ..blocks.reference import reference
from ..blocks.valve import pressure_valve
from ..model.pneumatics import chamber_volume
from ..sim.metrics import metrics
from ..sim.signals import signal
from ..sim.simulate import simulate
from .failures import explain
from .sampled_run import SAMPLED_TOLERANCES, sampled_response
from .settings import STATIC_RATIO, coefficients, valve_conductance

__all__ = ["DRIVE_NOMINAL_X", "METRIC_DISPLAY", "SAMPLED_TOLERANCES", "Runner", "TunerRun",
           "build_loop", "drive_block", "drive_values", "first_run", "format_metric",
           "run_settings", "sampled_response"]

#: Contraction [m] at which the drive's pressure controller takes the chamber's volume as
#: its nominal one: 25 mm, as :func:`pmctl.pressure_controller`'s default.
DRIVE_NOMINAL_X = 0.025

#: How the page shows each entry of :func:`pmctl.metrics`: (label, factor, unit).
METRIC_DISPLAY = {
    "rms_error": ("RMS error", 1e3, "mm"),
    "max_abs_error": ("max |e|", 1e3, "mm"),
    "iae": ("IAE", 1e3, "mm s"),
    "ise": ("ISE", 1e6, "mm^2 s"),
    "mean_pressure": ("mean pressure", 1e-3, "kPa"),
    "peak_pressure": ("peak pressure", 1e-3, "kPa"),
    "time_at_pressure_limit": ("time at a pressure limit", 1.0, "s"),
    "time_outside_model_range": ("time outside the identified band", 1.0, "s"),
}


def format_metric(key, value):
    """A metric as the page shows it: 4 significant digits in the unit of :data:`METRIC_DISPLAY`.

    Parameters
    ----------
    key : str
        A key of :func:`pmctl.metrics`.
    value : float
        Its value in SI units (m, m s, m^2 s, Pa, s).

    Returns
    -------
    str
        The number, without its unit.

    Examples
    --------
    >>> from pmctl.app.runs import format_metric
    >>> format_metric("rms_error", 6.8123e-4)
    '0.6812'
    """
    return f"{METRIC_DISPLAY[key][1] * value:.4g}"


def friction_block(settings):
    """The disturbance block of ``settings`` (its friction model, Coulomb and viscous levels)."""
    levels = (settings.coulomb, STATIC_RATIO * settings.coulomb, settings.viscous)
    if settings.friction == "stribeck":
        return stribeck_friction(*levels)
    if settings.friction == "lugre":
        return lugre_friction(*levels)
    return friction(settings.coulomb, settings.viscous)


def drive_values(settings):
    """The numbers the drive of ``settings`` is built from (dict, SI units).

    Parameters
    ----------
    settings : pmctl.app.settings.TunerSettings
        The page's settings; their ``drive_*`` fields are read.

    Returns
    -------
    dict
        ``C`` (the valve's sonic conductance from its nominal flow), ``P_supply``,
        ``V0`` (the chamber's), ``V`` (the controller's nominal volume: the chamber's at
        :data:`DRIVE_NOMINAL_X`, V1 and V2 the default chamber's), ``kp``, ``ki``.
    """
    V = float(chamber_volume(DRIVE_NOMINAL_X, settings.drive_V0, CHAMBER_DEFAULTS["V1"],
                             CHAMBER_DEFAULTS["V2"]))
    return {"C": valve_conductance(settings.drive_flow), "P_supply": settings.drive_supply,
            "V0": settings.drive_V0, "V": V, "kp": settings.drive_kp, "ki": settings.drive_ki}


def drive_block(settings):
    """The pneumatic drive of ``settings``, or None without one.

    The valve (:func:`pmctl.proportional_valve`) and the chamber
    (:func:`pmctl.muscle_chamber`) take the settings' conductance, supply pressure and
    V0, everything else at their defaults; the pressure controller
    (:func:`pmctl.pressure_controller`) the settings' gains and, as its nominal model,
    the same valve and the chamber's volume at 25 mm.

    Parameters
    ----------
    settings : pmctl.app.settings.TunerSettings
        The page's settings; ``drive`` switches the drive on, the ``drive_*`` fields set it.

    Returns
    -------
    control.InterconnectedSystem or None
        :func:`pmctl.pneumatic_drive` of those blocks; None when ``settings.drive`` is off.
    """
    if not settings.drive:
        return None
    d = drive_values(settings)
    return pneumatic_drive(
        valve=proportional_valve(C=d["C"], P_supply=d["P_supply"]),
        chamber=muscle_chamber(V0=d["V0"]),
        controller=pressure_controller(d["kp"], d["ki"], C=d["C"], P_supply=d["P_supply"],
                                       V=d["V"]))


def build_loop(settings):
    """The loop that ``settings`` describe, before its gains are applied.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The page's settings.

    Returns
    -------
    control.InterconnectedSystem
        :func:`pmctl.closed_loop` of the blocks of :func:`pmctl.controller_blocks`
        (on the ``model`` set and ``model_mass``), the muscle on the ``plant`` set and
        ``mass``, the friction
        block, the eq. 54 reference with the given offset and amplitude, the valve
        if ``valve_tau > 0`` and the pneumatic drive of :func:`drive_block` if ``drive``.

    Examples
    --------
    >>> from pmctl.app import TunerSettings, build_loop
    >>> build_loop(TunerSettings(valve_tau=0.03)).state_labels
    ['valve_P', 'plant_x', 'plant_v', 'ndo_z']
    """
    s = settings.check()
    controller, observer = loops.controller_blocks(s.controller, coefficients(s.controller_model),
                                                   M=s.controller_mass)
    return loops.closed_loop(controller, observer=observer,
                             plant=muscle_plant(coefficients(s.plant), M=s.mass),
                             disturbance=friction_block(s),
                             reference=reference(amplitude=s.amplitude, offset=s.offset),
                             valve=pressure_valve(s.valve_tau) if s.valve_tau > 0 else None,
                             pneumatics=drive_block(s))


@dataclass
class TunerRun:
    """The outcome of one run of the tuner.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The settings run (a copy).
    resp : control.TimeResponseData or None
        The response; None if the run failed.
    metrics : dict or None
        :func:`pmctl.metrics` of the response.
    error : str or None
        Why the run failed (the exception's message, completed by
        :func:`pmctl.app.failures.explain` where it says too little), or None.
    way_out : str or None
        What to change after a failure (:func:`pmctl.app.failures.explain`), or None.
    seconds : float
        Wall-clock time of building and simulating [s].
    warnings : list of str
        The response's pressure warnings (see :func:`pmctl.simulate`) and the warnings
        raised while building and simulating (a sample period near its stability limit,
        an overflow), each once; a failed run keeps those raised before it failed.
    pressure_limits : tuple of float
        The controller's pressure limits (P_min, P_max) [Pa].
    band : tuple of float
        Pressure band [Pa] where the plant's coefficient set was identified.
    number : int
        Number of the request that asked for the run (set by :class:`Runner`).
    """

    settings: object
    resp: object = None
    metrics: dict | None = None
    error: str | None = None
    way_out: str | None = None
    seconds: float = 0.0
    warnings: list = field(default_factory=list)
    pressure_limits: tuple = (math.nan, math.nan)
    band: tuple = VALID_PRESSURE_RANGE
    number: int = 0

    @property
    def ok(self):
        """Whether the run succeeded (bool)."""
        return self.error is None


def run_settings(settings):
    """Build, simulate and score the loop of ``settings``; a failure becomes a message.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The page's settings; ``settings.gains`` are passed as ``params``.

    Returns
    -------
    TunerRun
        With the response and :func:`pmctl.metrics` of it, or with ``error``
        set for bad settings (ValueError), an unreadable coefficient file
        (OSError) or a failed simulation (:class:`pmctl.SimulationError`, for
        example the law's denominator H1 reaching 0).

    Notes
    -----
    A continuous run is ``pmctl.simulate(loop, T=T, params=gains)``; a sampled one
    ``simulate_sampled(loop, T=T, Ts=Ts, sensor=..., params=gains,
    **SAMPLED_TOLERANCES)``: the numbers equal those of the same calls made by hand.

    Examples
    --------
    >>> from pmctl.app import TunerSettings, run_settings
    >>> run = run_settings(TunerSettings(T=1.0, gains={"pbc.eta_gain": 500.0}))
    >>> run.ok, sorted(run.metrics)[:2]
    (True, ['iae', 'ise'])
    """
    settings = copy.deepcopy(settings)
    start = time.perf_counter()
    run, loop = TunerRun(settings), None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            loop = build_loop(settings)
            params = dict(settings.gains)
            run.pressure_limits = _pressure_limits(loop, params)
            band = getattr(coefficients(settings.plant), "pressure_range", None)
            run.band = VALID_PRESSURE_RANGE if band is None else tuple(band)
            if settings.sampled:
                run.resp = sampled_response(settings, loop, params)
            else:
                run.resp = simulate(loop, T=settings.T, params=params)
            run.metrics = metrics(run.resp)
            run.warnings = list(getattr(run.resp, "warnings", None)
                                or _spool_warnings(run.resp))
        except (ValueError, OSError, ArithmeticError) as exc:
            run.resp, run.metrics = None, None
            failure = explain(settings, str(exc) or type(exc).__name__, loop)
            run.error, run.way_out = failure.cause, failure.way_out
    for message in (str(w.message) for w in caught):
        if message not in run.warnings:
            run.warnings.append(message)
    run.seconds = time.perf_counter() - start
    return run


def first_run(settings):
    """The run of ``settings``, kept for the next page that starts with the same settings.

    A served page shows the run of its initial settings in the document it first sends;
    every session on the same settings (and unchanged coefficient files) shares this one.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The settings.

    Returns
    -------
    TunerRun
        :func:`run_settings` of them; treat it as read-only.
    """
    stamp = tuple(Path(name).stat().st_mtime_ns if Path(name).is_file() else None
                  for name in (settings.plant, settings.model))
    return _first_run(settings.to_json(), stamp)


@lru_cache(maxsize=8)
def _first_run(text, stamp):
    from .settings import TunerSettings  # noqa: PLC0415

    return run_settings(TunerSettings.from_json(text))


def _spool_warnings(resp):
    """A sampled run's warning on its drive's saturated spool (simulate's own has the rest)."""
    if "u" not in (resp.output_labels or []) or resp.time.size < 2:
        return []
    t, saturated = resp.time, np.abs(signal(resp, "u")) >= 1.0 - 1e-9
    at = float(np.sum(np.diff(t)[saturated[:-1]]))      # held from one sample to the next
    if at <= 0:
        return []
    return [f"spool command of the drive saturated at +/-1 for {at:.3g} s (the valve's full "
            "flow limits the pressure rate)"]


def _pressure_limits(loop, params):
    merged = {**loop.params, **params}
    for block in loop.syslist:
        info = getattr(block, "pmctl_block", None)
        if info is not None and info.role == "controller" and "P_min" in info.bounds:
            return (float(merged[info.key("P_min")]), float(merged[info.key("P_max")]))
    return (math.nan, math.nan)


class Runner:
    """Run the latest requested settings in a background thread, debounced.

    Parameters
    ----------
    deliver : callable
        ``deliver(run)`` receives each :class:`TunerRun`, in the worker thread;
        a page hands it on to its own event loop.
    debounce : float, default 0.1
        Requests less than this apart [s], >= 0, form a burst (a slider being
        dragged): the first of a burst runs at once, the others wait until no newer
        request has come for this long, and only the latest of them runs.
    run : callable, default run_settings
        What a run is: ``run(settings) -> TunerRun``.

    Notes
    -----
    Requests that arrive while a run is going on replace one another: when the run
    ends, only the latest is run. A single change (a click, a key press) therefore
    starts its run without delay, and a drag shows its first position at once and its
    last one when it stops. Every delivered run carries the number of the
    request it answers; ``latest`` is the number of the newest request.

    Examples
    --------
    >>> from pmctl.app import Runner, TunerSettings
    >>> runs = []
    >>> runner = Runner(runs.append, debounce=0.0)
    >>> number = runner.request(TunerSettings(T=0.5))
    >>> runner.wait(timeout=60), runs[-1].number == number, runs[-1].ok
    (True, True, True)
    >>> runner.close()
    """

    def __init__(self, deliver, *, debounce=0.1, run=run_settings):
        if not (math.isfinite(debounce) and debounce >= 0):
            raise ValueError(f"debounce must be a finite number >= 0 s, got {debounce!r}")
        self._deliver, self._run, self.debounce = deliver, run, float(debounce)
        self._cond = threading.Condition()
        self._pending = None          # (number, settings, time to start)
        self._asked = -math.inf       # time of the last request
        self._busy = False
        self._closed = False
        self.latest = 0
        self.done = 0
        self._thread = threading.Thread(target=self._work, name="pmctl-tuner", daemon=True)
        self._thread.start()

    def take(self):
        """A request number for a run made outside the runner, counted as answered (int)."""
        with self._cond:
            self.latest += 1
            self.done = self.latest
            return self.latest

    def request(self, settings):
        """Ask for a run of ``settings`` (copied now); return the request's number (int)."""
        with self._cond:
            self.latest += 1
            now = time.monotonic()
            start = now + self.debounce if now - self._asked < self.debounce else now
            self._asked = now
            self._pending = (self.latest, copy.deepcopy(settings), start)
            self._cond.notify_all()
            return self.latest

    @property
    def idle(self):
        """Whether no run is going on and none is waiting (bool)."""
        with self._cond:
            return self._pending is None and not self._busy

    def wait(self, timeout=None):
        """Wait until the runner is idle; return whether it is (bool) within ``timeout`` [s]."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self._pending is not None or self._busy:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def close(self):
        """Stop the worker thread after its current run; later requests are not run."""
        with self._cond:
            self._closed = True
            self._pending = None
            self._cond.notify_all()

    def _work(self):
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                number, settings, start = self._pending
                delay = start - time.monotonic()
                if delay > 0:
                    self._cond.wait(delay)   # a newer request restarts the pause
                    continue
                self._pending, self._busy = None, True
            # the worker outlives any failure: a bug shows as a message, not a dead page
            try:
                result = self._run(settings)
            except Exception as exc:
                result = TunerRun(settings, error=f"unexpected {type(exc).__name__}: {exc}")
            result.number = number
            try:
                self._deliver(result)
            except Exception:
                traceback.print_exc()
            with self._cond:
                self._busy = False
                self.done = number
                self._cond.notify_all()
