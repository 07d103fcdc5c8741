"""Sliding-mode control (SMC) with a boundary layer, on the nominal muscle model."""

from __future__ import annotations

import numpy as np

from .._vector import clip, rows
from ..model.coefficients import resolve_coefficients
from ..model.laws import pressure_for_net_force
from ._block import BlockInfo, Bound, make_block
from ._checks import check_damping, check_pressure_limits
from ._limits import P_MAX_DEFAULT, P_MIN_DEFAULT, PRESSURE_BOUNDS
from .plant import BLEND_BOUND, COEFFICIENT_BOUNDS, GRAVITY_BOUND, MASS_BOUND, coefficient_relations

__all__ = ["smc_controller"]


def _relations(local):
    coefficient_relations(local)
    check_pressure_limits(local)


def smc_controller(coeffs="C", *, M=3.0, g=9.81, slope=30.0, switching_gain=30.0,
                   boundary_layer=0.1, P_min=P_MIN_DEFAULT, P_max=P_MAX_DEFAULT,
                   damping="velocity", v_blend=1e-3, name="smc"):
    r"""Sliding-mode tracking controller with a boundary layer, as a python-control block.

    Parameters
    ----------
    coeffs : str or mapping, default "C"
        Nominal coefficient set of the equivalent control.
    M : float, default 3.0
        Nominal mass [kg], > 0.
    g : float, default 9.81
        Gravitational acceleration [m/s^2], >= 0.
    slope : float, default 30.0
        Slope Lambda [1/s], > 0, of the sliding surface s = e' + Lambda e: on
        the surface the error decays as exp(-Lambda t).
    switching_gain : float, default 30.0
        Switching gain K [N], >= 0: the largest force the switching term adds;
        it must exceed the disturbance and model error for the surface to be
        reached.
    boundary_layer : float, default 0.1
        Half-width phi [m/s], > 0, of the boundary layer abs(s) <= phi in which
        the switching term is linear (sat instead of sign, no chattering).
    P_min, P_max : float, default 0 and 600e3
        Pressure limits [Pa]; 0 <= P_min < P_max.
    damping : {"velocity", "inflation", "deflation"}, default "velocity"
        Inflation/deflation rule of the nominal model (see :mod:`pmctl.model.laws`).
    v_blend : float, default 1e-3
        Velocity scale of the nominal damping blend [m/s], > 0.
    name : str, default "smc"
        Block name; parameters are ``"<name>.slope"``, ``"<name>.M"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Static block. Inputs ``x`` [m], ``v`` [m/s], ``x_ref`` [m], ``v_ref``
        [m/s], ``a_ref`` [m/s^2]; output ``P`` [Pa]. Design gains
        (``pmctl_block.gains``): ``slope``, ``switching_gain``,
        ``boundary_layer``.

    Notes
    -----
    With e = x - x_ref and the sliding surface s = e' + Lambda e, the law
    asks the muscle (eq. 12-16 on the nominal coefficients) for the net force

    .. math::

        F(P) - B(P)\dot x - K(P) x = \underbrace{M(\ddot x_{ref} - \Lambda\dot e + g)}_
        {\text{equivalent control}} - K\,\mathrm{sat}(s / \phi)

    and solves it for P with :func:`~pmctl.model.laws.pressure_for_net_force`;
    sat(y) = max(-1, min(1, y)). P is then clipped to [P_min, P_max]. On the
    nominal plant with an external force d the surface obeys

    .. math::

        M \dot s = -K\,\mathrm{sat}(s / \phi) + d

    so without disturbance: inside the layer (abs(s) <= phi) s decays with the
    time constant M phi / K; outside it, abs(s) falls at the rate K / M and
    reaches the layer after M (abs(s(0)) - phi) / K. A constant d leaves
    s = phi d / K and e = phi d / (K Lambda) (for abs(d) < K). Linearised at
    rest inside the layer the loop has the poles -Lambda and -K / (M phi).
    A state where H1 = F1 - B1 x' - K1 x <= 0 raises ValueError.

    Examples
    --------
    >>> from pmctl import smc_controller
    >>> smc = smc_controller(slope=30.0, switching_gain=30.0, boundary_layer=0.1)
    >>> smc.pmctl_block.gains
    ('slope', 'switching_gain', 'boundary_layer')
    >>> # holding the mass at rest on x_ref = 23 mm [kPa]
    >>> float(round(smc.output(0.0, [], [0.023, 0.0, 0.023, 0.0, 0.0])[0] / 1e3, 1))
    265.6
    """
    check_damping(damping)
    defaults = {**resolve_coefficients(coeffs), "M": M, "g": g, "slope": slope,
                "switching_gain": switching_gain, "boundary_layer": boundary_layer,
                "P_min": P_min, "P_max": P_max, "v_blend": v_blend}
    info = BlockInfo(
        name=name, role="controller",
        bounds={**COEFFICIENT_BOUNDS, "M": MASS_BOUND, "g": GRAVITY_BOUND,
                "slope": Bound("sliding surface slope", "1/s", lower=0.0, lower_open=True),
                "switching_gain": Bound("switching gain", "N", lower=0.0),
                "boundary_layer": Bound("boundary layer width", "m/s", lower=0.0,
                                        lower_open=True),
                **PRESSURE_BOUNDS, "v_blend": BLEND_BOUND},
        relations=_relations,
        gains=("slope", "switching_gain", "boundary_layer"),
    )

    def outfcn(t, state, u, params):
        p = info.local(params)
        x, v, x_ref, v_ref, a_ref = rows(u)
        e, e_dot = x - x_ref, v - v_ref
        s = e_dot + p["slope"] * e
        switching = p["switching_gain"] * clip(s / p["boundary_layer"], -1.0, 1.0)
        force = p["M"] * (a_ref - p["slope"] * e_dot + p["g"]) - switching
        P, _ = pressure_for_net_force(force, x, v, p, rule=damping, v_blend=p["v_blend"])
        return np.array([clip(P, p["P_min"], p["P_max"])])

    return make_block(None, outfcn, info=info, defaults=defaults,
                      inputs=["x", "v", "x_ref", "v_ref", "a_ref"], outputs=["P"])
