"""The pneumatic muscle pulling a mass against gravity (eq. 12-16)."""

from __future__ import annotations

import numpy as np

from .._vector import rows
from ..model.coefficients import COEFFICIENT_KEYS, TABLE1, resolve_coefficients, spring_breakpoint
from ..model.laws import net_muscle_force
from ._block import FINITE, BlockInfo, Bound, make_block
from ._checks import check_damping
from ._limits import VALID_PRESSURE_RANGE

__all__ = ["COEFFICIENT_BOUNDS", "MASS_BOUND", "muscle_plant"]

#: Bounds shared by every block that holds a coefficient set and a mass.
COEFFICIENT_BOUNDS = dict.fromkeys(COEFFICIENT_KEYS, FINITE)
MASS_BOUND = Bound("mass M", "kg", lower=0.0, lower_open=True)
GRAVITY_BOUND = Bound("gravity g", "m/s^2", lower=0.0)
BLEND_BOUND = Bound("damping blend velocity v_blend", "m/s", lower=0.0, lower_open=True)


def identified_pressure_range(coeffs):
    """Pressures [Pa] a coefficient set was identified over, or None when unknown.

    A :class:`~pmctl.CoefficientSet` carries its own; Table 1's sets (by name or by
    value) were identified over :data:`~pmctl.blocks._limits.VALID_PRESSURE_RANGE`.
    """
    if getattr(coeffs, "pressure_range", None) is not None:
        return tuple(coeffs.pressure_range)
    values = resolve_coefficients(coeffs)
    if any(values == dict(preset) for preset in TABLE1.values()):
        return VALID_PRESSURE_RANGE
    return None


def coefficient_relations(local) -> None:
    """Reject a coefficient set whose spring lines do not cross."""
    spring_breakpoint(local)


def muscle_plant(coeffs="C", *, M=3.0, g=9.81, damping="velocity", v_blend=1e-3,
                 p_rate_blend=1e4, name="plant"):
    r"""Pneumatic muscle lifting a mass against gravity, as a python-control block.

    Parameters
    ----------
    coeffs : str or mapping, default "C"
        Coefficient set: a :data:`~pmctl.TABLE1` preset (``"C"``, ``"C1"``,
        ``"C2"``) or a mapping with the keys of
        :data:`~pmctl.COEFFICIENT_KEYS`, in SI units.
    M : float, default 3.0
        Moving mass [kg], > 0. The paper gives none; 3 kg keeps the pressure
        along eq. 54 inside the identified 150-420 kPa band.
    g : float, default 9.81
        Gravitational acceleration [m/s^2], >= 0.
    damping : {"velocity", "pressure_rate", "inflation", "deflation"}, default "velocity"
        Inflation/deflation damping rule (see :mod:`pmctl.model.laws`).
        ``"pressure_rate"`` blends by the sign of dP/dt and adds an input
        ``P_dot`` [Pa/s] (from :func:`~pmctl.pressure_valve`).
    v_blend : float, default 1e-3
        Velocity scale of the smooth damping blend [m/s], > 0.
    p_rate_blend : float, default 1e4
        Pressure-rate scale of the ``"pressure_rate"`` blend [Pa/s], > 0.
    name : str, default "plant"
        Block name; parameters are ``"<name>.M"``, ``"<name>.F0"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``P`` [Pa] (muscle pressure) and ``d`` [N] (external force on
        the mass, positive in the contraction direction); states and outputs
        ``x`` [m] (contraction, 0 = fully deflated) and ``v`` [m/s].
        Parameters: the ten coefficients, ``M``, ``g``, ``v_blend``.

    Notes
    -----
    Eq. 12 with eq. 13-16, plus the external force d:

    .. math::

        \dot x = v, \qquad
        M \dot v = F_0 + F_1 P - (B_0 + B_1 P) v - (K_0 + K_1 P) x - M g + d

    K0, K1 are Table 1's ``Km`` below the breakpoint P* (about 224.8 kPa)
    and ``Kn`` from P* up, a continuous piecewise-linear law. The model was
    identified for about 150-420 kPa; outside that band it still evaluates,
    but its damping or force may lose physical meaning. The band a set was
    identified over (Table 1's, or a :class:`~pmctl.CoefficientSet`'s own) is
    kept in ``plant.pmctl_block.options["pressure_range"]`` (None when
    unknown), and :func:`~pmctl.simulate` warns when a run leaves it.

    Examples
    --------
    >>> from pmctl import muscle_plant
    >>> plant = muscle_plant("C", M=3.0)
    >>> plant.input_labels, plant.state_labels
    (['P', 'd'], ['x', 'v'])
    >>> # acceleration at rest at x = 0 with 300 kPa and no external force [m/s^2]
    >>> float(round(plant.dynamics(0.0, [0.0, 0.0], [300e3, 0.0])[1], 2))
    27.71
    """
    check_damping(damping, pressure_rate=True)
    by_rate = damping == "pressure_rate"
    defaults = {**resolve_coefficients(coeffs), "M": M, "g": g, "v_blend": v_blend,
                **({"p_rate_blend": p_rate_blend} if by_rate else {})}
    info = BlockInfo(
        name=name, role="plant",
        bounds={**COEFFICIENT_BOUNDS, "M": MASS_BOUND, "g": GRAVITY_BOUND, "v_blend": BLEND_BOUND,
                **({"p_rate_blend": Bound("pressure-rate blend scale", "Pa/s", lower=0.0,
                                          lower_open=True)} if by_rate else {})},
        relations=coefficient_relations,
        rest_state=lambda op, local: [op["x"], op["v"]],
        feedthrough=False,
        options={"law": "muscle_plant", "damping": damping,
                 "pressure_range": identified_pressure_range(coeffs)},
    )

    def updfcn(t, state, u, params):
        p = info.local(params)
        x, v = rows(state)
        if by_rate:
            P, d, rate = rows(u)
            force = net_muscle_force(P, x, v, p, rule=damping, p_rate=rate,
                                     p_rate_blend=p["p_rate_blend"])
        else:
            P, d = rows(u)
            force = net_muscle_force(P, x, v, p, rule=damping, v_blend=p["v_blend"])
        return np.array([v, (force - p["M"] * p["g"] + d) / p["M"]])

    return make_block(updfcn, lambda t, state, u, params: state[:2], info=info,
                      defaults=defaults, inputs=["P", "d", "P_dot"] if by_rate else ["P", "d"],
                      outputs=["x", "v"], states=["x", "v"])
