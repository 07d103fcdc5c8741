r"""The muscle model shared by the plant, the controllers and the observer.

One source for the force law of eq. 12-16 (and its compact form eq. 19):

.. math::

    M \ddot x = F(P) - B(P)\,\dot x - K(P)\,x - M g + d

with F(P) = F0 + F1 P, the piecewise spring law K(P) of Table 1 and the
inflation/deflation damping B(P). The plant integrates it; the controllers and
the observer use the same functions with their own, nominal, coefficients.

Every function here works elementwise on numpy arrays, so the same code serves
one system or a stacked batch.

Inflation/deflation rule
------------------------
The paper gives two damping laws, B0i + B1i P while inflating and B0d + B1d P
while deflating, but no rule to choose. Without pressure dynamics the sign of
the contraction velocity stands in for the sign of dP/dt, and a smooth blend
keeps the right-hand side differentiable::

    w = (1 + tanh(v / v_blend)) / 2        (w = 1: inflating, w = 0: deflating)
    B0 = w B0i + (1 - w) B0d,   B1 = w B1i + (1 - w) B1d

With pressure dynamics (a valve, :func:`pmctl.pressure_valve`) the plant can
blend by the sign of dP/dt instead, ``damping="pressure_rate"``:
w = (1 + tanh(P' / p_rate_blend)) / 2. ``damping="inflation"`` or
``"deflation"`` fixes one law.
"""

from __future__ import annotations

import math

import numpy as np

from .._vector import any_true, select, tanh
from .coefficients import spring_breakpoint

__all__ = [
    "DAMPING_RULES",
    "damping_coefficients",
    "inflation_weight",
    "net_force_of_terms",
    "net_muscle_force",
    "pressure_for_net_force",
    "pressure_terms",
    "spring_coefficients",
]

#: Names of the inflation/deflation damping rules.
DAMPING_RULES = ("velocity", "pressure_rate", "inflation", "deflation")


def spring_coefficients(P, coeffs):
    """Spring offset K0 [N/m] and gain K1 [N/(m Pa)] of the branch that holds at P.

    Parameters
    ----------
    P : float or array
        Muscle pressure [Pa].
    coeffs : mapping
        Coefficient set (see :mod:`pmctl.model.coefficients`).

    Returns
    -------
    K0, K1 : float or array
        ``Km0, Km1`` where P < P*, ``Kn0, Kn1`` where P >= P* (eq. 13); a
        one-range law (equal lines, P* = inf) is ``Km0, Km1`` everywhere.
    """
    low = P < spring_breakpoint(coeffs)
    return (select(low, coeffs["Km0"], coeffs["Kn0"]), select(low, coeffs["Km1"], coeffs["Kn1"]))


def damping_coefficients(v, coeffs, rule="velocity", v_blend=1e-3, *, p_rate=0.0,
                         p_rate_blend=1e4):
    """Damping offset B0 [N s/m] and gain B1 [N s/(m Pa)] at contraction velocity v.

    Parameters
    ----------
    v : float or array
        Contraction velocity [m/s].
    coeffs : mapping
        Coefficient set (see :mod:`pmctl.model.coefficients`).
    rule : {"velocity", "pressure_rate", "inflation", "deflation"}
        Inflation/deflation rule (see the module notes).
    v_blend : float
        Velocity scale of the smooth blend [m/s], used by ``"velocity"``.
    p_rate : float or array
        Pressure rate dP/dt [Pa/s], used by ``"pressure_rate"``.
    p_rate_blend : float
        Pressure-rate scale of the blend [Pa/s], used by ``"pressure_rate"``.

    Returns
    -------
    B0, B1 : float or array
        Blended coefficients of eq. 14-15.
    """
    w = inflation_weight(v, rule, v_blend, p_rate=p_rate, p_rate_blend=p_rate_blend)
    return (w * coeffs["B0i"] + (1.0 - w) * coeffs["B0d"],
            w * coeffs["B1i"] + (1.0 - w) * coeffs["B1d"])


def inflation_weight(v, rule="velocity", v_blend=1e-3, *, p_rate=0.0, p_rate_blend=1e4):
    """Weight w of the inflation damping law (1 inflating, 0 deflating) under ``rule``.

    Parameters
    ----------
    v : float or array
        Contraction velocity [m/s], used by ``"velocity"``.
    rule : {"velocity", "pressure_rate", "inflation", "deflation"}
        Inflation/deflation rule (see the module notes).
    v_blend : float
        Velocity scale of the smooth blend [m/s].
    p_rate : float or array
        Pressure rate dP/dt [Pa/s], used by ``"pressure_rate"``.
    p_rate_blend : float
        Pressure-rate scale of the blend [Pa/s].

    Returns
    -------
    float or array
        (1 + tanh(v / v_blend)) / 2, (1 + tanh(P' / p_rate_blend)) / 2, 1 or 0.
    """
    if rule == "velocity":
        return 0.5 * (1.0 + tanh(v / v_blend))
    if rule == "pressure_rate":
        return 0.5 * (1.0 + tanh(p_rate / p_rate_blend))
    if rule == "inflation":
        return 1.0
    if rule == "deflation":
        return 0.0
    raise ValueError(f"damping rule must be one of {DAMPING_RULES}, got {rule!r}")


def pressure_terms(P, coeffs):
    """The parts of the muscle's force that depend on the pressure alone.

    Parameters
    ----------
    P : float or array
        Muscle pressure [Pa].
    coeffs : mapping
        Coefficient set (see :mod:`pmctl.model.coefficients`).

    Returns
    -------
    tuple of float or array
        F(P) = F0 + F1 P [N], K(P) [N/m] (eq. 13), the inflation damping
        B0i + B1i P and the deflation damping B0d + B1d P [N s/m]: with
        :func:`net_force_of_terms`, the force of :func:`net_muscle_force` for
        many motions at one pressure (a replay of a record computes them once
        per step, not once per Runge-Kutta stage).
    """
    K0, K1 = spring_coefficients(P, coeffs)
    return (coeffs["F0"] + coeffs["F1"] * P, K0 + K1 * P,
            coeffs["B0i"] + coeffs["B1i"] * P, coeffs["B0d"] + coeffs["B1d"] * P)


def net_force_of_terms(terms, x, v, w):
    """Net muscle force [N] from :func:`pressure_terms`: F - (w B_i + (1 - w) B_d) v - K x.

    Parameters
    ----------
    terms : tuple
        ``pressure_terms(P, coeffs)``.
    x, v : float or array
        Contraction [m] and contraction velocity [m/s].
    w : float or array
        :func:`inflation_weight` at that motion.

    Returns
    -------
    float or array
        The force of :func:`net_muscle_force` (equal up to rounding: the
        damping is blended after the pressure terms, not before).
    """
    F, K, Bi, Bd = terms
    return F - (w * Bi + (1.0 - w) * Bd) * v - K * x


def net_muscle_force(P, x, v, coeffs, *, rule="velocity", v_blend=1e-3, p_rate=0.0,
                     p_rate_blend=1e4):
    """Force of the muscle on the mass, F(P) - B(P) v - K(P) x [N].

    Parameters
    ----------
    P : float or array
        Muscle pressure [Pa].
    x : float or array
        Contraction [m], 0 = fully deflated.
    v : float or array
        Contraction velocity [m/s].
    coeffs : mapping
        Coefficient set (see :mod:`pmctl.model.coefficients`).
    rule, v_blend, p_rate, p_rate_blend
        Damping rule and its inputs, see :func:`damping_coefficients`.

    Returns
    -------
    float or array
        F0 + F1 P - (B0 + B1 P) v - (K0 + K1 P) x, the right-hand side of
        eq. 12 without gravity.
    """
    K0, K1 = spring_coefficients(P, coeffs)
    B0, B1 = damping_coefficients(v, coeffs, rule, v_blend, p_rate=p_rate,
                                  p_rate_blend=p_rate_blend)
    return coeffs["F0"] + coeffs["F1"] * P - (B0 + B1 * P) * v - (K0 + K1 * P) * x


def pressure_for_net_force(force, x, v, coeffs, *, rule="velocity", v_blend=1e-3):
    """Pressure at which the muscle's net force equals ``force``, and its gain H1.

    Solves F(P) - B(P) v - K(P) x = force for P on the piecewise spring law.
    Where H1 = F1 - B1 v - K1 x is positive on both branches the net force
    grows monotonically with P, so the branch is chosen by comparing ``force``
    with the net force at the breakpoint P*: the returned P always lies on the
    branch whose coefficients produced it.

    Parameters
    ----------
    force : float or array
        Required net muscle force [N].
    x, v : float or array
        Contraction [m] and contraction velocity [m/s].
    coeffs : mapping
        Coefficient set (see :mod:`pmctl.model.coefficients`).
    rule, v_blend
        Damping rule, see :func:`damping_coefficients`.

    Returns
    -------
    P : float or array
        Pressure [Pa], not limited.
    H1 : float or array
        Pressure-to-force gain F1 - B1 v - K1 x [N/Pa] of the chosen branch.

    Raises
    ------
    ValueError
        If H1 <= 0 on the chosen branch: the pressure no longer acts in the
        contraction direction and the inverse has no meaning there.
    """
    p_star = spring_breakpoint(coeffs)
    B0, B1 = damping_coefficients(v, coeffs, rule, v_blend)
    # a one-range law (P* = inf) is all Km branch; elsewhere both branches agree at P*
    one_range = p_star == math.inf
    p_at = select(one_range, 0.0, p_star)
    k_star = coeffs["Km0"] + coeffs["Km1"] * p_at
    low = one_range | (force < coeffs["F0"] + coeffs["F1"] * p_at - (B0 + B1 * p_at) * v
                       - k_star * x)
    K0 = select(low, coeffs["Km0"], coeffs["Kn0"])
    K1 = select(low, coeffs["Km1"], coeffs["Kn1"])
    H1 = coeffs["F1"] - B1 * v - K1 * x
    if any_true(H1 <= 0.0):
        worst = np.unravel_index(np.argmin(H1), np.shape(H1)) if np.ndim(H1) else ()
        x_worst = np.broadcast_to(x, np.shape(H1))[worst]
        raise ValueError(
            f"control-law denominator H1 = F1 - B1 v - K1 x reached {np.min(H1):.3g} N/Pa "
            f"at contraction x = {x_worst:.4g} m; H1 must stay > 0 N/Pa (beyond that "
            "contraction, more pressure no longer pulls harder)"
        )
    P = (force - coeffs["F0"] + B0 * v + K0 * x) / H1
    return P, H1
