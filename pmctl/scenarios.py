"""The paper's simulation scenarios (section 5) as ready-made loops."""

from __future__ import annotations

import math
from functools import lru_cache

from .friction import friction
from .loops import CONTROLLERS, closed_loop, controller_blocks
from .observer import ndo
from .pbc import pbc_controller
from .pid import pid_controller
from .plant import muscle_plant
from .simulate import simulate

__all__ = ["PERIOD", "paper_loop", "run_scenario"]

#: Period of the eq. 54 reference [s] (omega = pi/2 rad/s).
PERIOD = 2.0 * math.pi / (0.5 * math.pi)


def paper_loop(controller="pbcndo", plant="C2", *, mass=3.0, coulomb=10.0, viscous=0.0,
               eta_gain=50.0, pid_gains=None, coeffs="C"):
    """The loop of section 5: controller and observer on C, muscle on ``plant``.

    Parameters
    ----------
    controller : str, default "pbcndo"
        One of :data:`~pmctl.CONTROLLERS` (``"pbcndo"``, ``"pbc"``, ``"pid"``,
        ``"smc"``, ``"adrc"``); every controller and observer uses the nominal
        set ``coeffs``, the others than PBC and PID their default gains.
    plant : {"C", "C1", "C2"} or mapping, default "C2"
        Coefficient set of the simulated muscle.
    mass : float, default 3.0
        Mass [kg], known to the controller and observer.
    coulomb, viscous : float, default 10.0, 0.0
        Friction: Coulomb level [N] and viscous coefficient [N s/m].
    eta_gain : float, default 50.0
        PBC damping injection gain [N s/m] (not used by the PID).
    pid_gains : mapping, optional
        ``{"kp", "ki", "kd"}`` for the PID; default :func:`~pmctl.pid_controller`'s.
    coeffs : {"C", "C1", "C2"} or mapping, default "C"
        Nominal coefficient set of the controller, observer and feedforward
        (the paper's C; a set fitted with :mod:`pmctl.identify` for another muscle).

    Returns
    -------
    control.InterconnectedSystem
        The loop of :func:`~pmctl.closed_loop` with reference eq. 54.

    Examples
    --------
    >>> from pmctl.scenarios import paper_loop
    >>> paper_loop("pbc", plant="C1").state_labels
    ['plant_x', 'plant_v']
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    plant_block = muscle_plant(plant, M=mass)
    disturbance = friction(coulomb, viscous)
    if controller == "pid":
        block, observer = pid_controller(**(pid_gains or {}), coeffs=coeffs, M=mass), None
    elif controller in ("pbc", "pbcndo"):
        block = pbc_controller(coeffs, M=mass, eta_gain=eta_gain)
        observer = ndo(coeffs, M=mass) if controller == "pbcndo" else None
    else:
        block, observer = controller_blocks(controller, coeffs, M=mass)
    return closed_loop(block, plant=plant_block, observer=observer, disturbance=disturbance)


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
