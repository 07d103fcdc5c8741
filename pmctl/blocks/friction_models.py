"""Friction with a Stribeck curve: a static map and the LuGre bristle model.

Both blocks are drop-in disturbances for :func:`~pmctl.closed_loop` (input
``v`` [m/s], output ``d`` [N], positive in the contraction direction), with
the same parameter names for the shared quantities as :func:`~pmctl.friction`.
"""

from __future__ import annotations

import math

import numpy as np

from .._vector import rows, tanh
from ._block import BlockInfo, Bound, make_block

__all__ = ["lugre_friction", "stribeck_friction", "stribeck_level"]

# Mass [kg] for which the default LuGre damping sigma1 makes the bristle mode
# critically damped: the default mass of muscle_plant.
_SIGMA1_MASS = 3.0

_COULOMB = Bound("Coulomb friction level F_c", "N", lower=0.0)
_STATIC = Bound("static friction level F_s", "N", lower=0.0)
_VISCOUS = Bound("viscous friction coefficient F_v", "N s/m", lower=0.0)
_V_STRIBECK = Bound("Stribeck velocity v_stribeck", "m/s", lower=0.0, lower_open=True)
_SHAPE = Bound("Stribeck shape exponent", "", lower=0.0, lower_open=True)
_V_S = Bound("friction smoothing velocity v_s", "m/s", lower=0.0, lower_open=True)
_SIGMA0 = Bound("bristle stiffness sigma0", "N/m", lower=0.0, lower_open=True)
_SIGMA1 = Bound("bristle damping sigma1", "N s/m", lower=0.0)


def stribeck_level(v, coulomb, static, v_stribeck, shape):
    r"""Magnitude g(v) of the Stribeck curve [N], without the viscous part.

    Parameters
    ----------
    v : float or array
        Contraction velocity [m/s].
    coulomb : float or array
        Coulomb level F_c [N], >= 0.
    static : float or array
        Static (breakaway) level F_s [N], >= F_c.
    v_stribeck : float or array
        Stribeck velocity v_st [m/s], > 0.
    shape : float or array
        Exponent of the Stribeck decay, > 0 (2 gives a Gaussian).

    Returns
    -------
    float or array
        g(v) = F_c + (F_s - F_c) exp(-abs(v / v_st)^shape), between F_c and F_s.

    Examples
    --------
    >>> from pmctl.blocks.friction_models import stribeck_level
    >>> float(stribeck_level(0.0, 10.0, 15.0, 5e-3, 2.0))
    15.0
    """
    return coulomb + (static - coulomb) * np.exp(-np.abs(v / v_stribeck) ** shape)


def _relations(name):
    """Relation check of a block called ``name``: static >= coulomb (elementwise)."""

    def check(local):
        static, coulomb = np.broadcast_arrays(local["static"], local["coulomb"])
        ok = static >= coulomb
        if not np.all(ok):
            first = int(np.argmin(ok.reshape(-1)))
            member = f" for member {first}" if ok.ndim else ""
            raise ValueError(
                f"{name}.static ({_STATIC.what}) must be >= {name}.coulomb = "
                f"{float(coulomb.flat[first]):g} N, got {float(static.flat[first])!r}{member}")

    return check


def stribeck_friction(coulomb=10.0, static=15.0, viscous=0.0, *, v_stribeck=5e-3, v_s=1e-3,
                      shape=2.0, name="friction"):
    r"""Coulomb, Stribeck and viscous friction as a static disturbance block.

    Parameters
    ----------
    coulomb : float, default 10.0
        Coulomb (sliding) friction level F_c [N], >= 0.
    static : float, default 15.0
        Static (breakaway) friction level F_s [N], >= ``coulomb``.
    viscous : float, default 0.0
        Viscous friction coefficient F_v [N s/m], >= 0.
    v_stribeck : float, default 5e-3
        Stribeck velocity v_st [m/s], > 0: the friction level falls from F_s
        towards F_c over a few v_st.
    v_s : float, default 1e-3
        Velocity scale [m/s] of the tanh that smooths sign(v), > 0, as in
        :func:`~pmctl.friction`. Near v = 0 the friction acts like a damper
        of F_s / v_s N s/m, which makes the loop stiff for small v_s. The
        peak force F_s is reached only where v_s << abs(v) << v_st.
    shape : float, default 2.0
        Exponent of the Stribeck decay [-], > 0 (2: Gaussian, 1: exponential).
    name : str, default "friction"
        Block name; parameters are ``"<name>.coulomb"``, ``"<name>.static"``,
        ``"<name>.viscous"``, ``"<name>.v_stribeck"``, ``"<name>.v_s"``,
        ``"<name>.shape"``.

    Returns
    -------
    control.NonlinearIOSystem
        Static block: input ``v`` [m/s] (contraction velocity), output ``d``
        [N] (force on the mass, positive in the contraction direction).

    Raises
    ------
    ValueError
        For a value outside its range or ``static < coulomb``, naming the
        parameter.

    Notes
    -----
    With the Stribeck level

    .. math::

        g(v) = F_c + (F_s - F_c)\, e^{-|v / v_{st}|^{\delta}}

    (δ = ``shape``), the force on the mass is

    .. math::

        d = -g(v) \tanh(v / v_s) - F_v v

    The tanh stands for sign(v), as in :func:`~pmctl.friction`, so that the
    right-hand side of a loop stays smooth at v = 0: infinitely
    differentiable for δ = 2, continuously differentiable for any δ > 0. With
    ``static = coulomb`` the block is :func:`~pmctl.friction`; zero friction
    (all three levels 0) is valid and gives d = 0.

    Examples
    --------
    >>> from pmctl import stribeck_friction
    >>> block = stribeck_friction(coulomb=10.0, static=15.0, viscous=50.0)
    >>> float(round(block.output(0.0, [], [0.05])[0], 6))     # sliding: -(F_c + F_v v)
    -12.5
    >>> float(round(block.output(0.0, [], [-0.05])[0], 6))
    12.5
    """
    info = BlockInfo(
        name=name, role="disturbance", options={"law": "stribeck_friction"},
        bounds={"coulomb": _COULOMB, "static": _STATIC, "viscous": _VISCOUS,
                "v_stribeck": _V_STRIBECK, "v_s": _V_S, "shape": _SHAPE},
        relations=_relations(name),
    )

    def outfcn(t, state, u, params):
        p = info.local(params)
        (v,) = rows(u)
        g = stribeck_level(v, p["coulomb"], p["static"], p["v_stribeck"], p["shape"])
        return np.array([-(g * tanh(v / p["v_s"]) + p["viscous"] * v)])

    return make_block(None, outfcn, info=info,
                      defaults={"coulomb": coulomb, "static": static, "viscous": viscous,
                                "v_stribeck": v_stribeck, "v_s": v_s, "shape": shape},
                      inputs=["v"], outputs=["d"])


def lugre_friction(coulomb=10.0, static=15.0, viscous=0.0, *, v_stribeck=5e-3, sigma0=1e5,
                   sigma1=None, shape=2.0, name="friction"):
    r"""LuGre dynamic friction (Canudas de Wit et al., 1995) as a disturbance block.

    Parameters
    ----------
    coulomb : float, default 10.0
        Coulomb (sliding) friction level F_c [N], > 0 (g(v) divides the
        bristle dynamics and tends to F_c at high speed, so it must not
        vanish; for no friction use ``friction(0.0)``).
    static : float, default 15.0
        Static (breakaway) friction level F_s [N], >= ``coulomb``.
    viscous : float, default 0.0
        Viscous friction coefficient F_v [N s/m], >= 0.
    v_stribeck : float, default 5e-3
        Stribeck velocity v_st [m/s], > 0.
    sigma0 : float, default 1e5
        Bristle stiffness [N/m], > 0 (the value of Canudas de Wit et al.).
        The friction force builds up over a presliding displacement of about
        F_s / sigma0 (0.15 mm for the defaults).
    sigma1 : float, optional
        Bristle damping [N s/m], >= 0. Default ``2 sqrt(sigma0 * 3 kg)``
        (1095 N s/m for sigma0 = 1e5 N/m): critical damping of the
        presliding mode (the mass on the bristle spring, M z'' + sigma1 z' +
        sigma0 z = 0) for pmctl's default mass of 3 kg, so that a velocity
        reversal does not ring the mass at sqrt(sigma0 / M) (about 30 Hz). A
        different mass M gives the damping ratio sqrt(3 kg / M). The default
        is computed from the ``sigma0`` given here; a run-time override of
        ``"<name>.sigma0"`` leaves ``"<name>.sigma1"`` as it is.
    shape : float, default 2.0
        Exponent of the Stribeck decay [-], > 0.
    name : str, default "friction"
        Block name; parameters are ``"<name>.coulomb"``, ``"<name>.static"``,
        ``"<name>.viscous"``, ``"<name>.v_stribeck"``, ``"<name>.sigma0"``,
        ``"<name>.sigma1"``, ``"<name>.shape"``.

    Returns
    -------
    control.NonlinearIOSystem
        Input ``v`` [m/s] (contraction velocity); state ``z`` [m] (mean
        bristle deflection, 0 at rest, the block's rest state); output ``d``
        [N] (force on the mass, positive in the contraction direction). The
        output depends directly on ``v`` (through z' and F_v v).

    Raises
    ------
    ValueError
        For a value outside its range or ``static < coulomb``, naming the
        parameter.

    Notes
    -----
    With the Stribeck level (δ = ``shape``)

    .. math::

        g(v) = F_c + (F_s - F_c)\, e^{-|v / v_{st}|^{\delta}}

    the bristle deflection and the friction force F are

    .. math::

        \dot z = v - \frac{\sigma_0 |v|}{g(v)} z, \qquad
        F = \sigma_0 z + \sigma_1 \dot z + F_v v, \qquad d = -F

    At constant v the deflection settles at z = g(v) sign(v) / sigma0, with
    time constant g(v) / (sigma0 abs(v)), where F is the Stribeck curve
    g(v) sign(v) + F_v v; near v = 0 the bristle acts as a spring of
    sigma0 N/m (presliding, stiction). If abs(z(0)) <= F_s / sigma0, then
    abs(z(t)) <= F_s / sigma0 for all t. The deflection is the state, so the
    sign of v needs no smoothing: abs(v) is not differentiable at v = 0, but it
    is Lipschitz, so the right-hand side is Lipschitz and the solution
    unique; a solver only sees a kink in z' at each velocity reversal.

    Examples
    --------
    >>> from pmctl import lugre_friction
    >>> block = lugre_friction(coulomb=10.0, static=15.0, sigma0=1e5)
    >>> block.state_labels, block.output_labels
    (['z'], ['d'])
    >>> round(block.params["friction.sigma1"], 1)     # 2 sqrt(sigma0 3 kg) [N s/m]
    1095.4
    >>> # steady sliding at 0.05 m/s (10 v_st, so g = F_c): z = F_c / sigma0 = 0.1 mm
    >>> float(round(block.dynamics(0.0, [1e-4], [0.05])[0], 12))
    0.0
    >>> float(round(block.output(0.0, [1e-4], [0.05])[0], 9))
    -10.0
    """
    if sigma1 is None:
        sigma1 = 2.0 * math.sqrt(_SIGMA0.check(f"{name}.sigma0", sigma0)
                                 * _SIGMA1_MASS)
    info = BlockInfo(
        name=name, role="disturbance", options={"law": "lugre_friction"},
        bounds={"coulomb": Bound(_COULOMB.what, "N", lower=0.0, lower_open=True),
                "static": _STATIC, "viscous": _VISCOUS, "v_stribeck": _V_STRIBECK,
                "sigma0": _SIGMA0, "sigma1": _SIGMA1, "shape": _SHAPE},
        relations=_relations(name),
        rest_state=lambda op, local: [0.0],
        feedthrough=True,
    )

    def bristle_rate(z, v, p):
        g = stribeck_level(v, p["coulomb"], p["static"], p["v_stribeck"], p["shape"])
        return v - p["sigma0"] * np.abs(v) * z / g

    def updfcn(t, state, u, params):
        p = info.local(params)
        (z,) = rows(state)
        (v,) = rows(u)
        return np.array([bristle_rate(z, v, p)])

    def outfcn(t, state, u, params):
        p = info.local(params)
        (z,) = rows(state)
        (v,) = rows(u)
        return np.array([-(p["sigma0"] * z + p["sigma1"] * bristle_rate(z, v, p)
                           + p["viscous"] * v)])

    return make_block(updfcn, outfcn, info=info,
                      defaults={"coulomb": coulomb, "static": static, "viscous": viscous,
                                "v_stribeck": v_stribeck, "sigma0": sigma0, "sigma1": sigma1,
                                "shape": shape},
                      inputs=["v"], outputs=["d"], states=["z"])
