"""A passivity monitor: the storage function and supply rate of the paper's argument, along a run.

With x1 = e = x - x_ref, x2 = e' + Lambda e (Lambda = ``slope``, 1 in the paper), the
controller's storage function (eq. 32 without the observer term) is
V = k x1^2 / 2 + M x2^2 / 2 (k = ``stiffness``, 1 in the paper). Along the nominal closed loop
M x2' = -k x1 - eta + w_tilde it obeys

    V' = -k Lambda x1^2 + y u,   y = x2,   u = w_tilde - eta,

so V' <= y u: the loop is passive from u to y, with the dissipation k Lambda x1^2. Here
w_tilde = d - d_hat is the part of the disturbance force the controller does not cancel. On a
plant that differs from the controller's model the lumped disturbance also contains the model
error, which d does not, and the inequality fails by about x2 times that error:
:func:`passivity_check` says by how much.
"""

from __future__ import annotations

import numpy as np

from .signals import signal

__all__ = ["passivity_check", "passivity_signals"]


def passivity_signals(resp, *, M=3.0, eta_gain=50.0, slope=1.0, stiffness=1.0):
    """Storage function, its rate and the supply rate of a PBC or PBCNDO run.

    Parameters
    ----------
    resp : control.TimeResponseData
        A response with outputs ``e``, ``v``, ``v_ref``, ``d`` and, with an
        observer, ``d_hat``; a fine output grid (1 ms) keeps the numerical
        derivative of V accurate.
    M : float, default 3.0
        The controller's nominal mass [kg].
    eta_gain, slope, stiffness : float, default 50, 1, 1
        The controller's gains (see :func:`~pmctl.pbc_controller`).

    Returns
    -------
    dict
        Arrays on ``resp.time``: ``V`` [J] (k x1^2/2 + M x2^2/2), ``V_dot`` [W]
        (central differences), ``supply`` [W] (y u = x2 (w_tilde - eta)),
        ``dissipation`` [W] (k Lambda x1^2) and ``margin`` [W]
        (supply - V_dot, >= 0 where passivity holds).

    Examples
    --------
    >>> from pmctl import closed_loop, friction, simulate
    >>> from pmctl.sim.passivity import passivity_signals
    >>> resp = simulate(closed_loop("pbcndo", disturbance=friction(10.0)), T=1.0, dt=0.0005)
    >>> sig = passivity_signals(resp)
    >>> bool(sig["margin"].min() > -1e-3 * abs(sig["supply"]).max())
    True
    """
    t = resp.time
    x1 = signal(resp, "e")
    x2 = signal(resp, "v") - signal(resp, "v_ref") + slope * x1
    d_hat = signal(resp, "d_hat") if "d_hat" in resp.output_labels else 0.0
    w_tilde = signal(resp, "d") - d_hat
    V = stiffness * x1**2 / 2 + M * x2**2 / 2
    V_dot = np.gradient(V, t, edge_order=2)
    supply = x2 * (w_tilde - eta_gain * x2)
    return {"V": V, "V_dot": V_dot, "supply": supply,
            "dissipation": stiffness * slope * x1**2, "margin": supply - V_dot}


def passivity_check(resp, **gains):
    """How well a run satisfies V' <= y u: the worst violation, absolute and relative.

    Parameters
    ----------
    resp : control.TimeResponseData
        As for :func:`passivity_signals`.
    **gains
        ``M``, ``eta_gain``, ``slope``, ``stiffness`` of the controller.

    Returns
    -------
    dict
        ``violation`` [W] (the largest V_dot - supply, 0 if none), ``relative``
        (that over the largest abs(supply)), ``time`` [s] where it occurs, and
        ``holds`` (relative violation below 1e-3, the accuracy of the
        numerical derivative on a 0.5 ms grid; a coarser grid or an abrupt
        start needs a looser reading).
    """
    sig = passivity_signals(resp, **gains)
    worst = int(np.argmin(sig["margin"]))
    violation = max(0.0, float(-sig["margin"][worst]))
    scale = float(np.max(np.abs(sig["supply"]))) or 1.0
    return {"violation": violation, "relative": violation / scale,
            "time": float(resp.time[worst]), "holds": violation / scale < 1e-3}
