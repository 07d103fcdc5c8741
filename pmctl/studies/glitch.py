"""The glitch study: whether the sampled, supervised controller forgets one bad sample.

A sensor that sends one reading 10 mm off, one velocity 1 m/s off, one NaN or five
NaN in a row: :func:`glitch_study` runs the paper's PBCNDO loop sampled every Ts with
the generated code's supervision (``simulate_sampled(..., safety=True)``, which gives
the compiled controller's pressures sample for sample) and measures how the tracking
error compares before and after the glitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..blocks.loops import closed_loop
from ..blocks.safety import CAUSES
from ..sim.sampled import faulty_sensor, position_sensor, simulate_sampled

__all__ = ["GLITCHES", "GlitchRow", "glitch_study"]

#: The glitches, by name: arguments of :func:`~pmctl.sim.sampled.faulty_sensor`.
GLITCHES = {
    "x 10 mm off": {"dx": 0.01},
    "v 1 m/s off": {"dv": 1.0},
    "one NaN": {"value": math.nan},
    "five NaN": {"value": math.nan, "count": 5},
}


@dataclass(frozen=True)
class GlitchRow:
    """One run of :func:`glitch_study`.

    Parameters
    ----------
    Ts : float
        Sample period [s].
    glitch : str
        A key of :data:`GLITCHES`.
    rms_before : float
        RMS tracking error over the ``window`` before the glitch [m].
    rms_after : float
        RMS tracking error over the ``window`` from ``settle`` after it [m].
    at_limit : float
        Fraction of the samples from ``settle`` after the glitch with the pressure at
        P_min or P_max.
    held, faults : int
        Samples the controller held, and samples in FAULT.
    causes : tuple of str
        Names of the causes of the held samples (:data:`~pmctl.blocks.safety.CAUSES`).
    """

    Ts: float
    glitch: str
    rms_before: float
    rms_after: float
    at_limit: float
    held: int
    faults: int
    causes: tuple

    @property
    def recovered(self) -> bool:
        """RMS error after at most twice the one before, and no pressure limit reached."""
        return self.rms_after <= 2.0 * self.rms_before and self.at_limit == 0.0


def glitch_study(periods=(0.001, 0.005, 0.01), glitches=None, *, t_glitch=5.0, settle=0.5,
                 window=2.0, loop=None):
    """The paper's loop, sampled and supervised, through one glitch of each kind.

    Parameters
    ----------
    periods : tuple of float, optional
        Sample periods [s]; default 1, 5 and 10 ms.
    glitches : mapping, optional
        Name -> :func:`~pmctl.sim.sampled.faulty_sensor` arguments; default
        :data:`GLITCHES`.
    t_glitch : float, default 5.0
        Time of the (first) faulty sample [s].
    settle : float, default 0.5
        Time after the glitch [s] from which the error is measured again.
    window : float, default 2.0
        Length [s] of the windows before the glitch and from ``settle`` after it (half
        a period of eq. 54).
    loop : InterconnectedSystem, optional
        Default ``closed_loop("pbcndo")``, read by a :func:`position_sensor`
        (10 um resolution, filtered-difference velocity).

    Returns
    -------
    list of GlitchRow
        One per period and glitch.

    Examples
    --------
    >>> from pmctl.studies.glitch import glitch_study
    >>> row, = glitch_study(periods=(0.01,), glitches={"one NaN": {"value": float("nan")}})
    >>> row.held, row.faults, row.causes, row.recovered
    (1, 0, ('INPUT_NOT_FINITE',), True)
    """
    loop = closed_loop("pbcndo") if loop is None else loop
    glitches = GLITCHES if glitches is None else glitches
    rows = []
    for Ts in periods:
        at = round(t_glitch / Ts)
        t0 = at * Ts
        for name, fault in glitches.items():
            sensor = faulty_sensor(position_sensor(), at=at, **fault)
            resp = simulate_sampled(loop, T=t0 + settle + window, Ts=Ts, sensor=sensor,
                                    safety=True)
            t = resp.time
            e = resp.outputs[resp.output_labels.index("e")]
            P = resp.outputs[resp.output_labels.index("P")]
            before = (t >= t0 - window) & (t < t0)
            after = t >= t0 + settle
            limits = _limits(loop)
            status = resp.controller_status
            rows.append(GlitchRow(
                Ts, name, float(np.sqrt(np.mean(e[before] ** 2))),
                float(np.sqrt(np.mean(e[after] ** 2))),
                float(np.mean((P[after] <= limits[0]) | (P[after] >= limits[1]))),
                int(np.sum(status == 1)), int(np.sum(status == 2)),
                tuple(CAUSES[c][0] for c in dict.fromkeys(resp.controller_cause[status == 1]))))
    return rows


def _limits(loop):
    """The controller's pressure limits [Pa] in the loop."""
    for block in loop.syslist:
        info = getattr(block, "pmctl_block", None)
        if info is not None and info.role == "controller":
            local = info.local(loop.params)
            return float(local["P_min"]), float(local["P_max"])
    raise ValueError(f"loop {loop.name!r} has no controller block")
