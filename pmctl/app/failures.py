"""Why a run of the tuner failed, and what to change: a failure's cause and a way out.

:func:`explain` turns the message of a failed :func:`~pmctl.app.run_settings` into a
:class:`Failure` the page shows: the cause in words and a way out (which setting to
change, and to what). A sampled run that diverges is explained from the loop itself:
:func:`diverged` reruns it up to the failure to name the state that ran away, compares
the held gains' steps c2 Ts / M and eta Ts / M with their limit 2 and asks
:func:`pmctl.blocks.stability.sampled_stability` for the largest stable Ts.
:func:`describe_settings` says in one line what a run was (the page shows it beside the
run after a failure, and beside the baseline).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass

import numpy as np

from ..blocks.stability import sampled_stability
from .sampled_run import sampled_response

__all__ = ["HELD_GAINS", "Failure", "describe_settings", "diverged", "explain"]

#: Gains [N s/m] whose held feedback steps a velocity-like mode by a factor 1 - gain Ts / M
#: over one sample (forward Euler for the observer's z, a held force on the plant's mass
#: for the damping injection): that step is stable while gain Ts / M < 2.
HELD_GAINS = {"c2": "the observer's gain c2", "eta_gain": "the damping injection gain eta"}

_BETWEEN = re.compile(r"between samples at t = ([-+0-9.eE]+) s failed")


@dataclass(frozen=True)
class Failure:
    """A failed run as the page explains it.

    Parameters
    ----------
    cause : str
        What went wrong, in words (the simulation's message, completed).
    way_out : str
        What to change to get a run again.
    """

    cause: str
    way_out: str


def describe_settings(settings):
    """The settings of a run in one line, in the page's units (str).

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The run's settings.

    Returns
    -------
    str
        Controller, gains, plant and model sets and masses, friction, reference, rig
        and simulated time, e.g. ``"pbcndo (eta_gain 500 N s/m), plant C2 at 3 kg, ..."``.

    Examples
    --------
    >>> from pmctl.app import TunerSettings
    >>> from pmctl.app.failures import describe_settings
    >>> describe_settings(TunerSettings(gains={"pbc.eta_gain": 500.0}))[:46]
    'pbcndo (eta_gain 500), plant C2 at 3 kg, model'
    """
    s = settings
    gains = ", ".join(f"{key.rpartition('.')[2]} {value:.4g}" for key, value in s.gains.items())
    model_mass = "the plant's mass" if s.model_mass is None else f"{s.model_mass:.4g} kg"
    rig = [f"Ts {1e3 * s.Ts:.4g} ms" if s.sampled else "continuous"]
    if s.valve_tau > 0:
        rig.append(f"valve lag {1e3 * s.valve_tau:.4g} ms")
    if s.drive:
        rig.append(f"pneumatic drive ({60000 * s.drive_flow:.4g} l/min, "
                   f"{1e-3 * s.drive_supply:.4g} kPa)")
    if s.has_sensor:
        rig.append(f"sensor {1e6 * s.sensor_resolution:.3g} um / {1e6 * s.sensor_noise:.3g} um")
    return (f"{s.controller}{f' ({gains})' if gains else ''}, plant {_name(s.plant)} at "
            f"{s.mass:.4g} kg, model {_name(s.controller_model)} at {model_mass}, "
            f"{s.friction} friction {s.coulomb:.4g} N / {s.viscous:.4g} N s/m, reference "
            f"{1e3 * s.offset:.4g} + {1e3 * s.amplitude:.4g} mm, {', '.join(rig)}, "
            f"T {s.T:.4g} s")


def _name(text):
    return text.replace("\\", "/").rpartition("/")[2]


def explain(settings, error, loop=None):
    """The cause and a way out of a failed run of ``settings``.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The settings that failed.
    error : str
        The failure's message (``TunerRun.error``).
    loop : control.InterconnectedSystem, optional
        The loop built from ``settings`` (needed to explain a diverged sampled run).

    Returns
    -------
    Failure
        ``error`` itself as the cause (completed for a diverged sampled run) and a way
        out that names the setting to change.
    """
    found = _BETWEEN.search(error)
    if found and settings.sampled and loop is not None:
        return diverged(settings, loop, float(found.group(1)), error)
    if "H1" in error:
        return Failure(error, "lower the reference offset or amplitude (the contraction the "
                       "law must reach), or choose a muscle whose law still holds there")
    if "coefficient set" in error or "coefficient file" in error:
        return Failure(error, "choose a Table 1 preset (C, C1, C2) or a coefficient file "
                       "written by 'pmctl identify'")
    if "largest stable Ts" in error:
        return Failure(error, "choose a sample period Ts at or below the largest stable one, "
                       "or lower the gains")
    if "must be" in error:
        return Failure(error, "set it within the range named; 'default gains' restores the "
                       "controller's gains")
    return Failure(error, "undo the last change (the plots still show the last run that "
                   "worked, with its settings below them), or lower the gains or the sample "
                   "period")


def diverged(settings, loop, t_fail, error=""):
    """Explain a sampled run whose states stopped being finite between two samples.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The run's settings (``Ts > 0``).
    loop : control.InterconnectedSystem
        Its loop (:func:`~pmctl.app.build_loop`).
    t_fail : float
        Start of the interval that failed [s].
    error : str, optional
        The simulation's message.

    Returns
    -------
    Failure
        Cause: the state that ran away (the one that grew most over the last ten
        samples before ``t_fail``, with its value), each held gain's step
        gain Ts / M against its limit 2 (:data:`HELD_GAINS`), and the largest
        stable Ts of the linearised loop at these gains. Way out: a Ts at or below
        that, or gains below 2 M / Ts.
    """
    s, params = settings, dict(settings.gains)
    merged = {**loop.params, **params}
    parts = [error.rstrip(": ").rstrip() or f"the sampled run failed at t = {t_fail:.4g} s"]
    runaway = _runaway(s, loop, params, t_fail)
    if runaway:
        parts.append(runaway)
    ways = []
    for key, value in merged.items():
        block, _, name = key.partition(".")
        if name not in HELD_GAINS or f"{block}.M" not in merged:
            continue
        M, gain = float(merged[f"{block}.M"]), float(value)
        step = gain * s.Ts / M
        short = "eta" if name == "eta_gain" else name
        verdict = "above" if step > 2.0 else "at" if step == 2.0 else "below"
        parts.append(f"{HELD_GAINS[name]}: {short} Ts / M = {gain:.6g} x {s.Ts:.4g} / {M:.4g} "
                     f"= {step:.4g}, {verdict} its limit 2 (one held step is stable for Ts < "
                     f"2 M / {short} = {2.0 * M / gain:.3g} s)")
        if step >= 2.0:
            ways.append(f"{short} below 2 M / Ts = {2.0 * M / s.Ts:.4g} N s/m")
    largest = _largest_stable_Ts(loop, s.Ts, params)
    if largest is not None:
        parts.append(f"the linearised sampled loop's largest stable Ts at these gains is "
                     f"{largest:.3g} s")
        ways.insert(0, f"a sample period Ts of at most {largest:.3g} s (or continuous time)")
    ways.append("a larger model mass M")
    return Failure("; ".join(parts), "choose " + ", or ".join(ways))


def _largest_stable_Ts(loop, Ts, params):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            value = sampled_stability(loop, Ts=Ts, params=params).largest_stable_Ts
    except ValueError:          # a loop the linearisation does not handle (a drive, ...)
        return None
    return value if np.isfinite(value) and value > 0 else None


def _runaway(settings, loop, params, t_fail):
    """The state that grew most over the last ten samples before ``t_fail`` (str or None)."""
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            resp = sampled_response(settings, loop, params, T=t_fail)
    except (ValueError, ArithmeticError):
        return None
    states = np.asarray(resp.states, dtype=float)
    if states.ndim != 2 or states.shape[1] < 2:
        return None
    back = max(0, states.shape[1] - 11)
    with np.errstate(all="ignore"):
        growth = np.abs(states[:, -1]) / np.maximum(np.abs(states[:, back]), 1e-12)
    growth = np.where(np.isfinite(growth), growth, np.inf)
    k = int(np.argmax(growth))
    label = loop.state_labels[k]
    t_last = float(resp.time[-1])
    return (f"the state {label} ran away: {states[k, -1]:.3g} at t = {t_last:.4g} s, "
            f"{growth[k]:.3g} times its value {t_last - float(resp.time[back]):.3g} s before")
