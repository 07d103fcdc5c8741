"""The PID baseline of Fig. 8, with gravity feedforward and anti-windup."""

from __future__ import annotations

import numpy as np

from .._vector import clip, rows, select
from ..model.coefficients import resolve_coefficients
from ..model.laws import pressure_for_net_force
from ._block import BlockInfo, Bound, make_block
from ._checks import check_choice, check_pressure_limits
from ._limits import P_MAX_DEFAULT, P_MIN_DEFAULT, PRESSURE_BOUNDS
from .plant import COEFFICIENT_BOUNDS, GRAVITY_BOUND, MASS_BOUND, coefficient_relations

__all__ = ["DERIVATIVE_MODES", "TUNED_GAINS", "pid_controller"]

#: How the PID obtains the error rate.
DERIVATIVE_MODES = ("velocity", "filtered")

#: Default gains [Pa/m, Pa/(m s), Pa s/m]: the result of :func:`pmctl.studies.tuning.tune_pid`
#: (minimum ISE on plant C, closed-loop poles slower than 50 rad/s). The paper gives none.
TUNED_GAINS = {"kp": 3.44485e7, "ki": 7.15503e8, "kd": 7.48927e5}


def _relations(local):
    coefficient_relations(local)
    check_pressure_limits(local)


def pid_controller(kp=TUNED_GAINS["kp"], ki=TUNED_GAINS["ki"], kd=TUNED_GAINS["kd"], *,
                   feedforward=True, derivative="velocity", tau_d=0.01, t_track=0.05,
                   coeffs="C", M=3.0, g=9.81, P_min=P_MIN_DEFAULT, P_max=P_MAX_DEFAULT,
                   name="pid"):
    r"""PID position controller with pressure limits, as a python-control block.

    Parameters
    ----------
    kp : float, default 3.44485e7
        Proportional gain [Pa/m], >= 0.
    ki : float, default 7.15503e8
        Integral gain [Pa/(m s)], >= 0.
    kd : float, default 7.48927e5
        Derivative gain [Pa s/m], >= 0.
    feedforward : bool, default True
        Add the static pressure that holds the mass at rest on x_ref against
        gravity, computed from the nominal model ``coeffs``, ``M``, ``g``.
    derivative : {"velocity", "filtered"}, default "velocity"
        ``"velocity"`` uses the measured error rate v_ref - v;
        ``"filtered"`` differentiates the position error through a
        first-order filter with time constant ``tau_d`` (one more state).
    tau_d : float, default 0.01
        Derivative filter time constant [s], > 0 (``"filtered"`` only).
    t_track : float, default 0.05
        Anti-windup tracking time constant [s], > 0: while P is clipped, the
        integrator is pulled back at rate (P_sat - P_raw) / (ki t_track).
    coeffs : str or mapping, default "C"
        Nominal coefficient set of the feedforward.
    M : float, default 3.0
        Nominal mass of the feedforward [kg], > 0.
    g : float, default 9.81
        Gravitational acceleration [m/s^2], >= 0.
    P_min, P_max : float, default 0 and 600e3
        Pressure limits [Pa]; 0 <= P_min < P_max.
    name : str, default "pid"
        Block name; parameters are ``"<name>.kp"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``x`` [m], ``v`` [m/s], ``x_ref`` [m], ``v_ref`` [m/s];
        states ``i`` [m s] (integral of x_ref - x) and, for the filtered
        derivative, ``f`` [m] (filtered error); output ``P`` [Pa].

    Notes
    -----
    With the tracking error eps = x_ref - x,

    .. math::

        P_{raw} = P_{ff}(x_{ref}) + k_p \varepsilon + k_i \int \varepsilon\,dt
        + k_d \dot\varepsilon, \qquad P = \mathrm{clip}(P_{raw}, P_{min}, P_{max})

    and the integrator state i obeys i' = eps + (P - P_raw) / (ki t_track)
    (back-calculation anti-windup). The paper gives no PID gains; the
    defaults :data:`TUNED_GAINS` come from the procedure of :mod:`pmctl.studies.tuning`.

    Examples
    --------
    >>> from pmctl import pid_controller
    >>> pid = pid_controller(kp=3e7, ki=3e8, kd=5e5)
    >>> pid.state_labels
    ['i']
    >>> # at rest on x_ref = 23 mm with no error the output is the feedforward [kPa]
    >>> float(round(pid.output(0.0, [0.0], [0.023, 0.0, 0.023, 0.0])[0] / 1e3, 1))
    265.6
    """
    check_choice("PID derivative mode", derivative, DERIVATIVE_MODES)
    filtered = derivative == "filtered"
    defaults = {"kp": kp, "ki": ki, "kd": kd, "tau_d": tau_d, "t_track": t_track,
                **resolve_coefficients(coeffs), "M": M, "g": g, "P_min": P_min, "P_max": P_max}
    info = BlockInfo(
        name=name, role="controller",
        bounds={"kp": Bound("proportional gain kp", "Pa/m", lower=0.0),
                "ki": Bound("integral gain ki", "Pa/(m s)", lower=0.0),
                "kd": Bound("derivative gain kd", "Pa s/m", lower=0.0),
                "tau_d": Bound("derivative filter time constant tau_d", "s", lower=0.0,
                               lower_open=True),
                "t_track": Bound("anti-windup time constant t_track", "s", lower=0.0,
                                 lower_open=True),
                **COEFFICIENT_BOUNDS, "M": MASS_BOUND, "g": GRAVITY_BOUND, **PRESSURE_BOUNDS},
        relations=_relations,
        gains=("kp", "ki", "kd"),
        options={"law": "pid_controller", "feedforward": bool(feedforward),
                 "derivative": derivative},
        rest_state=lambda op, local: [0.0] + ([op["x_ref"] - op["x"]] if filtered else []),
        feedthrough=("x", "x_ref") if filtered else True,
    )

    def law(state, u, p):
        x, v, x_ref, v_ref = rows(u)
        state = rows(state)
        eps = x_ref - x
        rate = (eps - state[1]) / p["tau_d"] if filtered else v_ref - v
        raw = p["kp"] * eps + p["ki"] * state[0] + p["kd"] * rate
        if feedforward:
            raw = raw + pressure_for_net_force(p["M"] * p["g"], x_ref, 0.0, p)[0]
        return eps, rate, raw, clip(raw, p["P_min"], p["P_max"])

    def updfcn(t, state, u, params):
        p = info.local(params)
        eps, rate, raw, P = law(state, u, p)
        # back-calculation; with ki = 0 the integrator has no effect and is not unwound
        ki = p["ki"]
        unwind = select(ki > 0, (P - raw) / (select(ki > 0, ki, 1.0) * p["t_track"]), 0.0)
        return np.array([eps + unwind, rate] if filtered else [eps + unwind])

    def outfcn(t, state, u, params):
        return np.array([law(state, u, info.local(params))[3]])

    return make_block(updfcn, outfcn, info=info, defaults=defaults,
                      inputs=["x", "v", "x_ref", "v_ref"], outputs=["P"],
                      states=["i", "f"] if filtered else ["i"])
