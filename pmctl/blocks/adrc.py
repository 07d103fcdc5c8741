"""Active disturbance rejection control (ADRC): a linear extended state observer and a PD law."""

from __future__ import annotations

import numpy as np

from .._vector import clip, rows
from ..model.coefficients import resolve_coefficients
from ..model.laws import net_muscle_force, pressure_for_net_force
from ._block import BlockInfo, Bound, make_block
from ._checks import check_damping, check_pressure_limits
from ._limits import P_MAX_DEFAULT, P_MIN_DEFAULT, PRESSURE_BOUNDS
from .plant import BLEND_BOUND, COEFFICIENT_BOUNDS, GRAVITY_BOUND, MASS_BOUND, coefficient_relations

__all__ = ["adrc_controller", "eso_step_response"]


def _relations(local):
    coefficient_relations(local)
    check_pressure_limits(local)


def eso_step_response(t, omega_o):
    r"""Fraction of a constant total disturbance that the ESO's estimate has reached at ``t``.

    Parameters
    ----------
    t : float or array
        Time since the disturbance appeared [s], >= 0.
    omega_o : float
        Observer bandwidth [rad/s], > 0.

    Returns
    -------
    float or array
        z3(t) / f for a constant f from t = 0, with the observer started on
        the true state and z3(0) = 0 (dimensionless).

    Notes
    -----
    The estimate follows f through omega_o^3 / (s + omega_o)^3, so

    .. math::

        \frac{z_3(t)}{f} = 1 - e^{-\omega_o t}\left(1 + \omega_o t
        + \tfrac12 (\omega_o t)^2\right)

    Examples
    --------
    >>> from pmctl.blocks.adrc import eso_step_response
    >>> round(float(eso_step_response(0.05, 100.0)), 4)    # after 5 / omega_o
    0.8753
    """
    wt = omega_o * np.asarray(t, dtype=float)
    return 1.0 - np.exp(-wt) * (1.0 + wt + 0.5 * wt * wt)


def adrc_controller(coeffs="C", *, M=3.0, g=9.81, omega_c=20.0, omega_o=100.0,
                    P_min=P_MIN_DEFAULT, P_max=P_MAX_DEFAULT, damping="velocity",
                    v_blend=1e-3, name="adrc"):
    r"""Linear ADRC: extended state observer of bandwidth omega_o, PD law of bandwidth omega_c.

    Parameters
    ----------
    coeffs : str or mapping, default "C"
        Nominal coefficient set of the muscle model that turns the force
        command into a pressure.
    M : float, default 3.0
        Nominal mass [kg], > 0; the observer's input gain is b0 = 1 / M.
    g : float, default 9.81
        Gravitational acceleration [m/s^2], >= 0.
    omega_c : float, default 20.0
        Controller bandwidth [rad/s], > 0: kp = omega_c^2, kd = 2 omega_c.
    omega_o : float, default 100.0
        Observer bandwidth [rad/s], > 0: observer gains 3 omega_o,
        3 omega_o^2, omega_o^3 (Gao's bandwidth parametrisation).
    P_min, P_max : float, default 0 and 600e3
        Pressure limits [Pa]; 0 <= P_min < P_max.
    damping : {"velocity", "inflation", "deflation"}, default "velocity"
        Inflation/deflation rule of the nominal model (see :mod:`pmctl.model.laws`).
    v_blend : float, default 1e-3
        Velocity scale of the nominal damping blend [m/s], > 0.
    name : str, default "adrc"
        Block name; parameters are ``"<name>.omega_c"``, ``"<name>.M"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``x`` [m], ``v`` [m/s], ``x_ref`` [m], ``v_ref`` [m/s],
        ``a_ref`` [m/s^2]; states ``z1`` [m], ``z2`` [m/s], ``z3`` [m/s^2]
        (estimates of x, x' and the total disturbance); output ``P`` [Pa].
        Design gains (``pmctl_block.gains``): ``omega_c``, ``omega_o``.

    Notes
    -----
    The controller commands u [N], the net muscle force beyond holding the
    weight, and the nominal muscle model (eq. 12-16) turns it into pressure:
    P solves F(P) - B(P) x' - K(P) x = u + M g
    (:func:`~pmctl.model.laws.pressure_for_net_force`), clipped to [P_min, P_max].
    The plant is then x'' = u / M + f, with the *total disturbance* f
    holding friction, load and every model error. The ESO estimates
    (x, x', f) from the position alone,

    .. math::

        \dot z_1 = z_2 + 3\omega_o (x - z_1), \quad
        \dot z_2 = z_3 + u_a / M + 3\omega_o^2 (x - z_1), \quad
        \dot z_3 = \omega_o^3 (x - z_1)

    where u_a = F(P) - B(P) x' - K(P) x - M g is the force of the pressure
    actually sent (u_a = u unless P was clipped, so a limit winds nothing
    up). The PD law on the estimates cancels f:

    .. math::

        u = M\left(\ddot x_{ref} + \omega_c^2 (x_{ref} - z_1)
        + 2\omega_c (\dot x_{ref} - z_2) - z_3\right)

    What is exact: on the nominal plant (the controller's coefficients and
    mass) with a constant external force d and P inside its limits, the
    observer errors (x - z1, x' - z2, f - z3) obey linear dynamics with the
    characteristic polynomial (s + omega_o)^3 whatever u is, and the
    tracking error obeys e'' + 2 omega_c e' + omega_c^2 e = omega_c^2 (x -
    z1) + 2 omega_c (x' - z2) + (f - z3), so the closed loop is linear with
    the poles (s + omega_c)^2 (s + omega_o)^3 at every operating point, and
    z3 follows f = d / M as :func:`eso_step_response`. On another plant
    (C1, C2, a drawn plant) the model error enters f through the state and
    the pressure, which shifts the poles: the design values are then an
    approximation, good while omega_o is well above the rate at which that
    error changes. The usual linear ADRC with a constant input gain b0 on P
    would instead put the muscle's spring and damping into f, and its poles
    would move even on the nominal plant; feeding the known model forward
    avoids that. The observer starts on the measured state with z3 = 0.
    In :func:`~pmctl.simulate_sampled` the observer is advanced by
    forward Euler, stable only while omega_o Ts is well below 2.

    Examples
    --------
    >>> from pmctl import adrc_controller
    >>> adrc = adrc_controller(omega_c=20.0, omega_o=100.0)
    >>> adrc.state_labels, adrc.pmctl_block.gains
    (['z1', 'z2', 'z3'], ('omega_c', 'omega_o'))
    >>> # on the reference at rest with no disturbance estimate: the holding pressure [kPa]
    >>> float(round(adrc.output(0.0, [0.023, 0.0, 0.0], [0.023, 0.0, 0.023, 0.0, 0.0])[0] / 1e3, 1))
    265.6
    """
    check_damping(damping)
    defaults = {**resolve_coefficients(coeffs), "M": M, "g": g, "omega_c": omega_c,
                "omega_o": omega_o, "P_min": P_min, "P_max": P_max, "v_blend": v_blend}
    info = BlockInfo(
        name=name, role="controller",
        bounds={**COEFFICIENT_BOUNDS, "M": MASS_BOUND, "g": GRAVITY_BOUND,
                "omega_c": Bound("controller bandwidth omega_c", "rad/s", lower=0.0,
                                 lower_open=True),
                "omega_o": Bound("observer bandwidth omega_o", "rad/s", lower=0.0,
                                 lower_open=True),
                **PRESSURE_BOUNDS, "v_blend": BLEND_BOUND},
        relations=_relations,
        rest_state=lambda op, local: [op["x"], op["v"], 0.0],
        gains=("omega_c", "omega_o"),
    )

    def law(state, u, p):
        """Pressure sent [Pa] and the force it asks of the nominal muscle [N]."""
        x, v, x_ref, v_ref, a_ref = rows(u)
        z1, z2, z3 = rows(state)
        wc = p["omega_c"]
        force = p["M"] * (a_ref + wc * wc * (x_ref - z1) + 2.0 * wc * (v_ref - z2) - z3)
        P, _ = pressure_for_net_force(force + p["M"] * p["g"], x, v, p, rule=damping,
                                      v_blend=p["v_blend"])
        return clip(P, p["P_min"], p["P_max"]), x, v, z1, z2, z3

    def updfcn(t, state, u, params):
        p = info.local(params)
        P, x, v, z1, z2, z3 = law(state, u, p)
        applied = (net_muscle_force(P, x, v, p, rule=damping, v_blend=p["v_blend"])
                   - p["M"] * p["g"])
        wo = p["omega_o"]
        miss = x - z1
        return np.array([z2 + 3.0 * wo * miss, z3 + applied / p["M"] + 3.0 * wo * wo * miss,
                         wo * wo * wo * miss])

    def outfcn(t, state, u, params):
        return np.array([law(state, u, info.local(params))[0]])

    return make_block(updfcn, outfcn, info=info, defaults=defaults,
                      inputs=["x", "v", "x_ref", "v_ref", "a_ref"], outputs=["P"],
                      states=["z1", "z2", "z3"])
