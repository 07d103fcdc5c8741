r"""What a sampled controller accepts from its sensors, and what it commands in a fault.

A controller on a rig reads a sensor that can glitch, drop out or send garbage,
and it must never pass that on to the valve. The generated C code
(:func:`pmctl.codegen.generate_c`) and its Python mirror in the sampled loop
(``simulate_sampled(..., safety=...)``) supervise every sample the same way:

1. **Plausible inputs.** x, v, x_ref, v_ref, a_ref finite; x and x_ref in
   [x_min, x_max] [m]; \\|v\\| and \\|v_ref\\| <= v_max [m/s]; \\|a_ref\\| <= a_max
   [m/s^2]; \\|x - x_last\\| <= dx_max (n + 1) [m], x_last the last accepted
   contraction and n the samples rejected since. A rejected sample, or one where
   the law is undefined (H1 <= 0), holds the last pressure and does not step
   the observer or any other state: status ``HELD``.
2. **Finite states.** After the step the pressure, the estimate and every
   state must be finite; else, or after ``held_max`` rejected samples in a
   row, the controller latches ``FAULT`` and commands ``P_safe`` [Pa] until
   ``init`` or ``reset``.
3. **Parameters** are checked in ``init`` with the ranges of the Python blocks;
   invalid ones latch ``BAD_PARAMS``, and the pressure is then P_safe if it and
   the limits are valid, else P_min if the limits are, else 0 Pa.

Whatever the status, the pressure is finite and inside [P_min, P_max].
:data:`STATUS` and :data:`CAUSES` are the codes both implementations return.
"""

from __future__ import annotations

import math

from ._block import Bound

__all__ = ["CAUSES", "SAFETY_BOUNDS", "SAFETY_DEFAULTS", "STATUS", "safety_limits"]

#: Status codes of a supervised step: code -> (C name, meaning).
STATUS = {
    0: ("OK", "the law was applied and the states stepped"),
    1: ("HELD", "sample rejected (an input not finite or not plausible, or the law undefined): "
                "last pressure held, states kept"),
    2: ("FAULT", "latched fault: the safe pressure P_safe until init or reset"),
    3: ("BAD_PARAMS", "a parameter is out of its range (found by init): the safe pressure"),
}

#: Why the last sample was not OK: code -> (C name, meaning). Kept in the state as ``cause``.
CAUSES = {
    0: ("NONE", "no rejection"),
    1: ("INPUT_NOT_FINITE", "an input is NaN or infinite"),
    2: ("X_RANGE", "measured contraction x outside [x_min, x_max]"),
    3: ("V_RANGE", "measured velocity |v| > v_max"),
    4: ("X_JUMP", "x moved more than dx_max per sample since the last accepted one"),
    5: ("REFERENCE", "reference outside [x_min, x_max], |v_ref| > v_max or |a_ref| > a_max"),
    6: ("LAW_UNDEFINED", "the law is undefined here (H1 = F1 - B1 v - K1 x <= 0 N/Pa)"),
    7: ("STATE_NOT_FINITE", "the step gave a pressure, estimate or state that is not finite"),
    8: ("HELD_TOO_LONG", "held_max samples rejected in a row"),
    9: ("BAD_START", "the start passed to init is not finite or not plausible"),
    10: ("BAD_PARAMS", "a parameter is out of its range"),
}

#: Default limits (x range [m], speed [m/s], reference acceleration [m/s^2], rejected samples
#: in a row). The x range is generous: it catches garbage (a disconnected sensor, FLT_MAX)
#: on any muscle. The speed bound 0.5 m/s is above what a loaded muscle reaches on the paper's
#: rigs and below a velocity glitch of 1 m/s, which the paper's slow error dynamics (slope
#: 1/s) would take seconds to forget; set both to your rig's stroke and speed.
SAFETY_DEFAULTS = {"x_min": -0.1, "x_max": 0.5, "v_max": 0.5, "a_max": 100.0, "held_max": 10}

#: Valid range of every limit.
SAFETY_BOUNDS = {
    "x_min": Bound("lowest plausible contraction x_min", "m"),
    "x_max": Bound("highest plausible contraction x_max", "m"),
    "v_max": Bound("speed bound v_max", "m/s", lower=0.0, lower_open=True),
    "a_max": Bound("reference acceleration bound a_max", "m/s^2", lower=0.0, lower_open=True),
    "dx_max": Bound("largest change of x per sample dx_max", "m", lower=0.0, lower_open=True),
    "held_max": Bound("rejected samples in a row before a fault held_max", "", lower=1.0,
                      upper=1e6),
    "P_safe": Bound("pressure commanded in a fault P_safe", "Pa", lower=0.0),
}


def safety_limits(Ts, P_min, P_max, **limits):
    """The supervision limits of a controller sampled every ``Ts``, checked.

    Parameters
    ----------
    Ts : float
        Sample period [s], > 0.
    P_min, P_max : float
        The controller's pressure limits [Pa].
    **limits
        Any of ``x_min``, ``x_max`` [m], ``v_max`` [m/s], ``a_max`` [m/s^2],
        ``dx_max`` [m] (default ``v_max * Ts``: the speed bound over one
        period), ``held_max`` (an integer, default 10) and ``P_safe`` [Pa]
        (default ``P_min``: the muscle vented); defaults in
        :data:`SAFETY_DEFAULTS`.

    Returns
    -------
    dict
        Every limit, as floats.

    Raises
    ------
    ValueError
        For an unknown name, a value out of :data:`SAFETY_BOUNDS`, x_min >=
        x_max, a held_max that is not an integer, or P_safe outside [P_min, P_max].

    Examples
    --------
    >>> limits = safety_limits(0.01, 0.0, 600e3)
    >>> limits["dx_max"], limits["held_max"], limits["P_safe"]
    (0.005, 10.0, 0.0)
    """
    unknown = [k for k in limits if k not in SAFETY_BOUNDS]
    if unknown:
        raise ValueError(f"unknown safety limit {unknown[0]!r}; the limits are "
                         f"{', '.join(SAFETY_BOUNDS)}")
    values = {**SAFETY_DEFAULTS, **{k: v for k, v in limits.items() if v is not None}}
    values.setdefault("dx_max", float(values["v_max"]) * Ts)
    values.setdefault("P_safe", P_min)
    checked = {k: SAFETY_BOUNDS[k].check(f"safety.{k}", values[k]) for k in SAFETY_BOUNDS}
    check_safety_relations(checked, P_min, P_max)
    return checked


def check_safety_relations(limits, P_min, P_max):
    """Raise ValueError unless x_min < x_max, held_max is whole and P_safe in [P_min, P_max]."""
    if not limits["x_min"] < limits["x_max"]:
        raise ValueError(f"safety limits must satisfy x_min < x_max, got x_min = "
                         f"{limits['x_min']:g} m and x_max = {limits['x_max']:g} m")
    if limits["held_max"] != math.floor(limits["held_max"]):
        raise ValueError(f"safety.held_max must be a whole number of samples, got "
                         f"{limits['held_max']!r}")
    if not P_min <= limits["P_safe"] <= P_max:
        raise ValueError(f"safety.P_safe must lie in [P_min, P_max] = [{P_min:g}, {P_max:g}] Pa, "
                         f"got {limits['P_safe']:g} Pa")
