"""The paper's simulation scenarios (section 5), run once and remembered."""

from __future__ import annotations

from functools import lru_cache

from ..blocks.loops import paper_loop
from ..sim.simulate import simulate

__all__ = ["run_scenario"]


@lru_cache(maxsize=64)
def _cached(controller, plant, mass, coulomb, viscous, eta_gain, pid_items, T, dt):
    loop = paper_loop(controller, plant, mass=mass, coulomb=coulomb, viscous=viscous,
                      eta_gain=eta_gain, pid_gains=dict(pid_items) if pid_items else None)
    return simulate(loop, T=T, dt=dt)


def run_scenario(controller="pbcndo", plant="C2", *, mass=3.0, coulomb=10.0, viscous=0.0,
                 eta_gain=50.0, pid_gains=None, T=10.0, dt=0.01):
    """Simulate :func:`paper_loop`, remembering the result for the same settings.

    Parameters
    ----------
    controller, plant, mass, coulomb, viscous, eta_gain, pid_gains
        As for :func:`paper_loop` (``plant`` must be a preset name here).
    T : float, default 10.0
        End time [s].
    dt : float, default 0.01
        Output interval [s].

    Returns
    -------
    control.TimeResponseData
        The response of :func:`~pmctl.simulate`; treat it as read-only, it
        is shared between callers with the same settings.
    """
    pid_items = tuple(sorted(pid_gains.items())) if pid_gains else None
    return _cached(controller, plant, float(mass), float(coulomb), float(viscous),
                   float(eta_gain), pid_items, float(T), float(dt))
