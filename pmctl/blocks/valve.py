"""A proportional pressure valve: the muscle pressure follows the command with a lag."""

from __future__ import annotations

import numpy as np

from .._vector import clip, rows
from ._block import BlockInfo, Bound, make_block
from ._checks import check_pressure_limits
from ._limits import P_MAX_DEFAULT, P_MIN_DEFAULT, PRESSURE_BOUNDS

__all__ = ["pressure_valve"]


def pressure_valve(tau=0.03, *, slew_rate=None, P_min=P_MIN_DEFAULT, P_max=P_MAX_DEFAULT,
                   name="valve"):
    r"""Proportional pressure valve with a first-order lag and an optional slew limit.

    Parameters
    ----------
    tau : float, default 0.03
        Time constant of the pressure lag [s], > 0. Proportional valves on
        muscles of this size are in the 10-100 ms range; the paper has none.
    slew_rate : float, optional
        Largest rate of pressure change [Pa/s], > 0; default no limit.
    P_min, P_max : float, default 0 and 600e3
        Pressure range the valve can deliver [Pa]; the command is clipped to it.
    name : str, default "valve"
        Block name; parameters are ``"<name>.tau"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Input ``P_cmd`` [Pa] (the controller's pressure command); state ``P``
        [Pa]; outputs ``P`` [Pa] (muscle pressure) and ``P_dot`` [Pa/s].

    Notes
    -----
    .. math::

        \dot P = \mathrm{clip}\left(\frac{\mathrm{clip}(P_{cmd}, P_{min}, P_{max}) - P}{\tau},
        -r, r\right)

    with r the slew rate. A step of the command from P0 to P1 inside the range
    gives P(t) = P1 + (P0 - P1) exp(-t / tau) while the slew limit is not
    reached. :func:`~pmctl.closed_loop` puts it between controller and muscle
    (``valve=``); :func:`~pmctl.simulate` starts it at the pressure that holds
    the plant at rest.

    Examples
    --------
    >>> from pmctl import pressure_valve
    >>> valve = pressure_valve(tau=0.05)
    >>> valve.input_labels, valve.output_labels
    (['P_cmd'], ['P', 'P_dot'])
    >>> float(valve.dynamics(0.0, [200e3], [300e3])[0])      # (300 - 200) kPa / 50 ms
    2000000.0
    """
    limited = slew_rate is not None
    defaults = {"tau": tau, "P_min": P_min, "P_max": P_max,
                **({"slew_rate": slew_rate} if limited else {})}
    info = BlockInfo(
        name=name, role="valve",
        bounds={"tau": Bound("valve time constant tau", "s", lower=0.0, lower_open=True),
                **PRESSURE_BOUNDS,
                **({"slew_rate": Bound("valve slew rate", "Pa/s", lower=0.0, lower_open=True)}
                   if limited else {})},
        relations=check_pressure_limits,
        rest_state=lambda op, local: [op["P"]],
        options={"law": "pressure_valve", "slew_limited": limited},
    )

    def rate(state, u, p):
        (P,) = rows(state)
        (command,) = rows(u)
        rate = (clip(command, p["P_min"], p["P_max"]) - P) / p["tau"]
        return clip(rate, -p["slew_rate"], p["slew_rate"]) if limited else rate

    def updfcn(t, state, u, params):
        return np.array([rate(state, u, info.local(params))])

    def outfcn(t, state, u, params):
        return np.array(np.broadcast_arrays(state[0], rate(state, u, info.local(params))))

    return make_block(updfcn, outfcn, info=info, defaults=defaults, inputs=["P_cmd"],
                      outputs=["P", "P_dot"], states=["P"])
