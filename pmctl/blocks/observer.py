"""The nonlinear disturbance observer (NDO) of section 4.2, eq. 45-50."""

from __future__ import annotations

import numpy as np

from .._vector import rows
from ..model.coefficients import resolve_coefficients
from ..model.laws import net_muscle_force
from ._block import DISCRETISATIONS, BlockInfo, Bound, make_block
from ._checks import check_damping
from .plant import BLEND_BOUND, COEFFICIENT_BOUNDS, GRAVITY_BOUND, MASS_BOUND, coefficient_relations

__all__ = ["ndo"]


def _errors(x, v, x_ref, v_ref):
    e, e_dot = x - x_ref, v - v_ref
    return e, e_dot, e_dot + e          # x1, x1', x2


def ndo(coeffs="C", *, M=3.0, g=9.81, c1=1.0, c2=600.0, damping="velocity", v_blend=1e-3,
        discretisation="euler", name="ndo"):
    r"""Nonlinear disturbance observer (eq. 45-50) as a python-control block.

    Parameters
    ----------
    coeffs : str or mapping, default "C"
        Nominal coefficient set of the observer's model.
    M : float, default 3.0
        Nominal mass [kg], > 0.
    g : float, default 9.81
        Gravitational acceleration [m/s^2], >= 0.
    c1 : float, default 1.0
        Gain on x1 = e [N/m], >= 0. It cancels from the estimate's dynamics
        in continuous time (see Notes); the paper requires c1 > 0.
    c2 : float, default 600.0
        Gain on x2 = e' + e [N s/m], > 0. The estimate follows the
        disturbance with time constant M / c2 (5 ms for the defaults). The
        paper gives no value.
    damping : {"velocity", "inflation", "deflation"}, default "velocity"
        Inflation/deflation rule of the nominal model (see :mod:`pmctl.model.laws`).
    v_blend : float, default 1e-3
        Velocity scale of the nominal damping blend [m/s], > 0.
    discretisation : {"euler", "zoh"}, default "euler"
        How a sampled loop (:func:`~pmctl.simulate_sampled`, the generated C
        code) steps z from one sample to the next. For held inputs dz/dt =
        -(c2 / M) z + b is linear in z, and ``"zoh"`` steps it exactly: the
        observer's own pole exp(-c2 Ts / M) is inside the unit circle for
        every Ts. ``"euler"`` is one forward-Euler step, pole 1 - c2 Ts / M,
        which is -1 for the defaults at Ts = 10 ms. In the closed loop the
        difference is not the observer's pole alone: the PBCNDO loop with the
        default gains has a mode near -1 at Ts = 10 ms either way (spectral
        radius of the linearised loop 1.10 with ``"zoh"``, 1.0008 with
        ``"euler"``, :func:`~pmctl.blocks.stability.sampled_stability`); it is
        stable up to 9.5 ms with ``"zoh"`` and 9.9 ms with ``"euler"``. At 5 ms
        and below both are stable. A continuous simulation ignores it.
    name : str, default "ndo"
        Block name; parameters are ``"<name>.c2"``, ``"<name>.M"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``x`` [m], ``v`` [m/s], ``x_ref`` [m], ``v_ref`` [m/s],
        ``a_ref`` [m/s^2] and ``P`` [Pa], the pressure actually applied;
        state ``z`` [N]; output ``d_hat`` [N], the estimate of the lumped
        disturbance force.

    Notes
    -----
    With x1 = e = x - x_ref and x2 = e' + e, the nominal model (eq. 43) is
    M x2' = M f2 + H1 P + w, where M f2 + H1 P = F(P) - B(P) x' - K(P) x - M g
    - M x_ref'' + M e'. The observer (eq. 50, with z a scalar) is

    .. math::

        \hat\omega = z + c_1 x_1 + c_2 x_2, \qquad
        \dot z = -c_1(-x_1 + x_2) - \frac{c_2}{M}\left(M f_2 + H_1 P + \hat\omega\right)

    so that on the nominal model, whatever P is applied,

    .. math::

        \dot{\hat\omega} = \frac{c_2}{M}\left(\omega - \hat\omega\right)

    It is driven by the applied pressure, so it stays exact under pressure
    limits or with another controller (eq. 51-52 hold only for eq. 38 unclipped).

    Examples
    --------
    >>> from pmctl import ndo
    >>> observer = ndo(c2=600.0)
    >>> observer.state_labels, observer.output_labels
    (['z'], ['d_hat'])
    >>> float(observer.output(0.0, [5.0], [0.02, 0.0, 0.02, 0.0, 0.0, 250e3])[0])
    5.0
    """
    check_damping(damping)
    if discretisation not in DISCRETISATIONS:
        raise ValueError(f"discretisation must be one of {', '.join(map(repr, DISCRETISATIONS))}"
                         f", got {discretisation!r}")
    defaults = {**resolve_coefficients(coeffs), "M": M, "g": g, "c1": c1, "c2": c2,
                "v_blend": v_blend}

    def rest_state(op, local):
        # z(0) that makes d_hat(0) = 0 at the start of the run
        e = op["x"] - op["x_ref"]
        return [-(local["c1"] * e + local["c2"] * (op["v"] - op["v_ref"] + e))]

    info = BlockInfo(
        name=name, role="observer",
        bounds={**COEFFICIENT_BOUNDS, "M": MASS_BOUND, "g": GRAVITY_BOUND,
                "c1": Bound("observer gain c1", "N/m", lower=0.0),
                "c2": Bound("observer gain c2", "N s/m", lower=0.0, lower_open=True),
                "v_blend": BLEND_BOUND},
        relations=coefficient_relations,
        rest_state=rest_state,
        gains=("c2",),
        options={"law": "ndo", "damping": damping, "discretisation": discretisation},
        hold_rate=lambda local: [local["c2"] / local["M"]],
        feedthrough=("x", "v", "x_ref", "v_ref"),
    )

    def estimate(z, x1, x2, p):
        return z + p["c1"] * x1 + p["c2"] * x2

    def updfcn(t, state, u, params):
        p = info.local(params)
        x, v, x_ref, v_ref, a_ref, P = rows(u)
        x1, x1_dot, x2 = _errors(x, v, x_ref, v_ref)
        model_force = (net_muscle_force(P, x, v, p, rule=damping, v_blend=p["v_blend"])
                       - p["M"] * (p["g"] + a_ref) + p["M"] * x1_dot)
        return np.array([-p["c1"] * x1_dot
                         - p["c2"] / p["M"] * (model_force + estimate(state[0], x1, x2, p))])

    def outfcn(t, state, u, params):
        x, v, x_ref, v_ref, _, _ = rows(u)
        x1, _, x2 = _errors(x, v, x_ref, v_ref)
        return np.array([estimate(state[0], x1, x2, info.local(params))])

    return make_block(updfcn, outfcn, info=info, defaults=defaults,
                      inputs=["x", "v", "x_ref", "v_ref", "a_ref", "P"], outputs=["d_hat"],
                      states=["z"])
