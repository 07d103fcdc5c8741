"""Beyond the paper: what a valve, sampled control, sensor noise and richer friction do.

Figures 11-14 (``pmctl figures --only 11,12,13,14``) compare the PBC (eta_gain 50), PBCNDO
(eta_gain 50, c2 600 N s/m) and the tuned PID on plant C2 with the paper's reference, one
effect at a time; everything else is as in :mod:`pmctl.paper.figures`. Each returns a
:class:`~pmctl.paper.figures.FigureResult` with one metrics row per setting and controller.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..blocks.friction import friction
from ..blocks.friction_models import lugre_friction, stribeck_friction
from ..blocks.loops import closed_loop, controller_blocks
from ..blocks.pbc import pbc_controller
from ..blocks.plant import muscle_plant
from ..blocks.reference import reference
from ..blocks.valve import pressure_valve
from ..sim.sampled import position_sensor, simulate_sampled
from ..sim.simulate import rest_state, simulate
from .figures import FigureResult, metrics_row

__all__ = ["REALISM_FIGURES", "fig11", "fig12", "fig13", "fig14", "realistic_loop",
           "sampling_limit"]

CONTROLLER_LABELS = {"pbc": "PBC eta_gain=50", "pbcndo": "PBCNDO eta_gain=50",
                     "pid": "PID tuned"}


def realistic_loop(controller, *, valve_tau=None, disturbance=None, plant="C2"):
    """The paper's loop on ``plant`` with an optional valve and another friction block.

    Parameters
    ----------
    controller : str
        One of :data:`~pmctl.CONTROLLERS`, with its default gains on the nominal set C.
    valve_tau : float, optional
        Time constant of a :func:`~pmctl.pressure_valve` [s]; default no valve.
    disturbance : control.NonlinearIOSystem, optional
        Friction block; default 10 N smoothed Coulomb friction.
    plant : str, default "C2"
        Coefficient set of the muscle.

    Returns
    -------
    control.InterconnectedSystem
        The loop of :func:`~pmctl.closed_loop`.
    """
    block, observer = controller_blocks(controller)
    valve = None if valve_tau is None else pressure_valve(valve_tau)
    return closed_loop(block, observer=observer, plant=muscle_plant(plant), valve=valve,
                       disturbance=friction(10.0) if disturbance is None else disturbance)


def _sweep_plot(fig_id, title, xlabel, settings, run):
    result = FigureResult(None)
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    for controller, label in CONTROLLER_LABELS.items():
        rms = []
        for name, value in settings:
            resp = run(controller, value)
            row = metrics_row(fig_id, name, label, resp)
            result.rows.append(row)
            result.responses[f"{label}, {name}"] = resp
            rms.append(1e3 * row["rms_error_m"])
        ax.plot([v for _, v in settings], rms, "o-", label=label)
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMS tracking error [mm]")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    result.figure = fig
    return result


def fig11(*, T=10.0):
    """Fig. 11: RMS error against the valve time constant (plant C2, 10 N Coulomb).

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s].

    Returns
    -------
    pmctl.paper.figures.FigureResult
        One row per valve time constant (0 = no valve, 10, 30, 100 ms) and controller.
    """
    taus = [0.0, 0.01, 0.03, 0.1]
    return _sweep_plot(
        "fig11", "Fig. 11: pressure valve lag (first order), continuous control, plant C2",
        "valve time constant [ms]", [(f"valve tau {1e3 * t:g} ms", 1e3 * t) for t in taus],
        lambda c, tau_ms: simulate(realistic_loop(c, valve_tau=tau_ms / 1e3 or None), T=T))


def fig12(*, T=10.0):
    """Fig. 12: RMS error against the sample period of controller and observer (plant C2).

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s].

    Returns
    -------
    pmctl.paper.figures.FigureResult
        One row per sample period (2, 5, 10, 20 ms) and controller.
    """
    periods = [2.0, 5.0, 10.0, 20.0]
    return _sweep_plot(
        "fig12", "Fig. 12: sampled control with zero-order hold, plant C2, Coulomb 10 N",
        "sample period Ts [ms]", [(f"Ts {p:g} ms", p) for p in periods],
        lambda c, ms: simulate_sampled(realistic_loop(c), T=T, Ts=ms / 1e3, rtol=1e-8,
                                       atol=1e-10))


def fig13(*, T=10.0):
    """Fig. 13: RMS error against position noise, sampled at 10 ms with a 10 um sensor.

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s].

    Returns
    -------
    pmctl.paper.figures.FigureResult
        One row per noise level (0, 10, 30, 100 um standard deviation) and controller.
    """
    noise = [0.0, 10.0, 30.0, 100.0]
    return _sweep_plot(
        "fig13", "Fig. 13: sensor noise (10 um resolution, velocity by filtered difference, "
        "tau 5 ms), Ts 10 ms", "position noise standard deviation [um]",
        [(f"noise {n:g} um", n) for n in noise],
        lambda c, um: simulate_sampled(realistic_loop(c), T=T, Ts=0.01, rtol=1e-8, atol=1e-10,
                                       sensor=position_sensor(1e-5, um * 1e-6, seed=0)))


def fig14(*, T=10.0):
    """Fig. 14: RMS error for three friction models at the same Coulomb level (plant C2).

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s].

    Returns
    -------
    pmctl.paper.figures.FigureResult
        One row per friction model (smoothed Coulomb 10 N; Stribeck with 15 N static
        level; LuGre with the same curve) and controller.
    """
    models = {"Coulomb": lambda: friction(10.0),
              "Stribeck": lambda: stribeck_friction(10.0, 15.0),
              "LuGre": lambda: lugre_friction(10.0, 15.0)}
    result = FigureResult(None)
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    width = 0.25
    for k, (controller, label) in enumerate(CONTROLLER_LABELS.items()):
        rms = []
        for model, make in models.items():
            resp = simulate(realistic_loop(controller, disturbance=make()), T=T)
            row = metrics_row("fig14", f"{model} friction", label, resp)
            result.rows.append(row)
            result.responses[f"{label}, {model}"] = resp
            rms.append(1e3 * row["rms_error_m"])
        ax.bar(np.arange(len(models)) + (k - 1) * width, rms, width, label=label)
    ax.set_xticks(np.arange(len(models)), list(models))
    ax.set_yscale("log")
    ax.set_xlabel("friction model (Coulomb level 10 N)")
    ax.set_ylabel("RMS tracking error [mm]")
    ax.set_title("Fig. 14: friction models, continuous control, plant C2", fontsize=10)
    ax.legend(fontsize=8)
    result.figure = fig
    return result


def sampling_limit(Ts, *, M=3.0, low=1.0, high=5000.0, T=2.0, tol=5.0):
    """Largest stable eta_gain [N s/m] of the PBC sampled every ``Ts``, found by bisection.

    Parameters
    ----------
    Ts : float
        Sample period [s].
    M : float, default 3.0
        Mass [kg] (plant and controller).
    low, high : float, default 1 and 5000
        Bracket of eta_gain [N s/m]; ``low`` must be stable.
    T : float, default 2.0
        Length of each trial run [s].
    tol : float, default 5.0
        Width of the final bracket [N s/m].

    Returns
    -------
    float
        The stable end of the final bracket. The analysis of the law's fast mode
        -eta/M held for Ts predicts about 2 M / Ts.

    Notes
    -----
    A trial starts 1 mm off a constant reference on the nominal plant without
    friction and counts as stable if the error over the last quarter of the
    run stays below 1 mm and the pressure never reaches a limit.
    """
    def stable(eta):
        loop = closed_loop(pbc_controller(M=M, eta_gain=eta), plant=muscle_plant(M=M),
                           disturbance=friction(0.0),
                           reference=reference(lambda t: (0.025, 0.0, 0.0)))
        try:
            resp = simulate_sampled(loop, T=T, Ts=Ts, rtol=1e-8, atol=1e-10,
                                    x0=rest_state(loop, overrides={"plant_x": 0.026}))
        except ValueError:
            return False
        e = resp.outputs[resp.output_labels.index("e")]
        P = resp.outputs[resp.output_labels.index("P")]
        quarter = e.size // 4
        return bool(np.max(np.abs(e[-quarter:])) < 1e-3 and 0 < P.min() and P.max() < 600e3)

    while high - low > tol:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if stable(mid) else (low, mid)
    return low


#: Figure number -> function, for the figures beyond the paper.
REALISM_FIGURES = {11: fig11, 12: fig12, 13: fig13, 14: fig14}
