"""The passivity-based controller (PBC) of section 4.1, eq. 38."""

from __future__ import annotations

import numpy as np

from .._vector import clip, rows
from ..model.coefficients import resolve_coefficients
from ..model.laws import pressure_for_net_force
from ._block import BlockInfo, Bound, make_block
from ._checks import check_damping, check_pressure_limits
from ._limits import P_MAX_DEFAULT, P_MIN_DEFAULT, PRESSURE_BOUNDS
from .plant import BLEND_BOUND, COEFFICIENT_BOUNDS, GRAVITY_BOUND, MASS_BOUND, coefficient_relations

__all__ = ["pbc_controller"]


def _relations(local):
    coefficient_relations(local)
    check_pressure_limits(local)


def pbc_controller(coeffs="C", *, M=3.0, g=9.81, eta_gain=50.0, slope=1.0, stiffness=1.0,
                   P_min=P_MIN_DEFAULT, P_max=P_MAX_DEFAULT, damping="velocity",
                   v_blend=1e-3, name="pbc"):
    r"""Passivity-based tracking controller (eq. 38) as a python-control block.

    Parameters
    ----------
    coeffs : str or mapping, default "C"
        Nominal coefficient set the law is built on (the paper uses C while
        the plant may be C1 or C2).
    M : float, default 3.0
        Nominal mass [kg], > 0.
    g : float, default 9.81
        Gravitational acceleration [m/s^2], >= 0.
    eta_gain : float, default 50.0
        Damping injection gain lambda [N s/m], >= 0: eta = lambda (e' + e).
        The paper uses 50 (Fig. 3) and 500 (Fig. 4).
    slope : float, default 1.0
        Weight Lambda [1/s] of e in the passive output x2 = e' + Lambda e;
        the paper's law has 1.
    stiffness : float, default 1.0
        Weight k [N/m] of e in the storage function V = k e^2/2 + M x2^2/2;
        the paper's law has 1, which leaves a slow pole near -1 rad/s.
    P_min, P_max : float, default 0 and 600e3
        Pressure limits [Pa]; 0 <= P_min < P_max.
    damping : {"velocity", "inflation", "deflation"}, default "velocity"
        Inflation/deflation rule of the nominal model (see :mod:`pmctl.model.laws`).
    v_blend : float, default 1e-3
        Velocity scale of the nominal damping blend [m/s], > 0.
    name : str, default "pbc"
        Block name; parameters are ``"<name>.eta_gain"``, ``"<name>.M"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Static block. Inputs ``x`` [m], ``v`` [m/s] (measured contraction and
        velocity), ``x_ref`` [m], ``v_ref`` [m/s], ``a_ref`` [m/s^2], ``d_hat``
        [N] (disturbance estimate, 0 without an observer); output ``P`` [Pa].

    Notes
    -----
    With e = x - x_ref, x2 = e' + Lambda e and eta = lambda x2, the law asks
    the muscle for the net force

    .. math::

        F(P) - B(P)\dot x - K(P) x = M \ddot x_{ref} - M \Lambda \dot e
        + M g - k e - \eta - \hat\omega

    which for Lambda = k = 1 is eq. 38 solved for P:
    P = (M x_ref'' + B0 x' - M e' + K0 x - e + Mg - F0 - w_hat - eta) / H1,
    H1 = F1 - B1 x' - K1 x. The spring branch (Km or Kn) is the one on which
    the returned P lies. On the nominal plant with force w the error obeys

    .. math::

        M \ddot e + (M \Lambda + \lambda) \dot e + (k + \lambda \Lambda) e
        = \omega - \hat\omega

    P is then clipped to [P_min, P_max]. A state where H1 <= 0 raises ValueError.

    Examples
    --------
    >>> from pmctl import pbc_controller
    >>> pbc = pbc_controller(eta_gain=50.0)
    >>> # holding the mass at rest on x_ref = 23 mm [kPa]
    >>> float(round(pbc.output(0.0, [], [0.023, 0.0, 0.023, 0.0, 0.0, 0.0])[0] / 1e3, 1))
    265.6
    """
    check_damping(damping)
    defaults = {**resolve_coefficients(coeffs), "M": M, "g": g, "eta_gain": eta_gain,
                "slope": slope, "stiffness": stiffness, "P_min": P_min, "P_max": P_max,
                "v_blend": v_blend}
    info = BlockInfo(
        name=name, role="controller",
        bounds={**COEFFICIENT_BOUNDS, "M": MASS_BOUND, "g": GRAVITY_BOUND,
                "eta_gain": Bound("damping injection gain eta_gain", "N s/m", lower=0.0),
                "slope": Bound("error weight slope", "1/s", lower=0.0, lower_open=True),
                "stiffness": Bound("error stiffness", "N/m", lower=0.0, lower_open=True),
                **PRESSURE_BOUNDS, "v_blend": BLEND_BOUND},
        relations=_relations,
        gains=("eta_gain", "slope", "stiffness"),
        options={"law": "pbc_controller", "damping": damping},
    )

    def outfcn(t, state, u, params):
        p = info.local(params)
        x, v, x_ref, v_ref, a_ref, d_hat = rows(u)
        e, e_dot = x - x_ref, v - v_ref
        eta = p["eta_gain"] * (e_dot + p["slope"] * e)
        force = (p["M"] * (a_ref - p["slope"] * e_dot + p["g"]) - p["stiffness"] * e
                 - eta - d_hat)
        P, _ = pressure_for_net_force(force, x, v, p, rule=damping, v_blend=p["v_blend"])
        return np.array([clip(P, p["P_min"], p["P_max"])])

    return make_block(None, outfcn, info=info, defaults=defaults,
                      inputs=["x", "v", "x_ref", "v_ref", "a_ref", "d_hat"], outputs=["P"])
