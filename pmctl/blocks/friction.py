"""Friction on the moving mass: the exogenous disturbance of section 5."""

from __future__ import annotations

import numpy as np

from .._vector import rows, tanh
from ._block import BlockInfo, Bound, make_block

__all__ = ["friction", "friction_force"]


def friction_force(v, coulomb, viscous, v_s):
    """Friction force on the mass [N], positive in the contraction direction.

    Parameters
    ----------
    v : float or array
        Contraction velocity [m/s].
    coulomb : float
        Coulomb level Fc [N], >= 0.
    viscous : float
        Viscous coefficient Fv [N s/m], >= 0.
    v_s : float
        Velocity scale of the smoothed sign [m/s], > 0.

    Returns
    -------
    float or array
        d = -(Fc tanh(v / v_s) + Fv v).
    """
    return -(coulomb * tanh(v / v_s) + viscous * v)


def friction(coulomb=10.0, viscous=0.0, *, v_s=1e-3, name="friction"):
    r"""Coulomb plus viscous friction as a disturbance block.

    Parameters
    ----------
    coulomb : float, default 10.0
        Coulomb friction level Fc [N], >= 0 (the paper uses 0.01, 10 and 30 N).
    viscous : float, default 0.0
        Viscous friction coefficient Fv [N s/m], >= 0 (the paper gives no value).
    v_s : float, default 1e-3
        Velocity scale [m/s] of the tanh that smooths sign(v), > 0. Near v = 0
        the friction acts like a damper of Fc / v_s N s/m, which makes the loop
        stiff for small v_s.
    name : str, default "friction"
        Block name; parameters are ``"<name>.coulomb"``, ``"<name>.viscous"``,
        ``"<name>.v_s"``.

    Returns
    -------
    control.NonlinearIOSystem
        Static block: input ``v`` [m/s], output ``d`` [N].

    Notes
    -----
    .. math::

        d = -\left(F_c \tanh(v / v_s) + F_v v\right)

    Zero friction (``coulomb=0, viscous=0``) is valid and gives d = 0.

    Examples
    --------
    >>> from pmctl import friction
    >>> block = friction(coulomb=10.0, viscous=50.0)
    >>> float(round(block.output(0.0, [], [0.02])[0], 6))
    -11.0
    """
    info = BlockInfo(
        name=name, role="disturbance", options={"law": "friction"},
        bounds={
            "coulomb": Bound("Coulomb friction", "N", lower=0.0),
            "viscous": Bound("viscous friction coefficient", "N s/m", lower=0.0),
            "v_s": Bound("friction smoothing velocity v_s", "m/s", lower=0.0, lower_open=True),
        },
    )

    def outfcn(t, state, u, params):
        p = info.local(params)
        (v,) = rows(u)
        return np.array([friction_force(v, p["coulomb"], p["viscous"], p["v_s"])])

    return make_block(None, outfcn, info=info,
                      defaults={"coulomb": coulomb, "viscous": viscous, "v_s": v_s},
                      inputs=["v"], outputs=["d"])
