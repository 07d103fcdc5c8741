"""Reference trajectories: position, velocity and acceleration as a source block."""

from __future__ import annotations

import math

import numpy as np

from .._vector import clip
from ._block import BlockInfo, Bound, make_block
from ._checks import check_choice

__all__ = ["REFERENCE_SHAPES", "reference"]

#: Names of the built-in reference shapes.
REFERENCE_SHAPES = ("sine", "step")


def _sin_cos(phase):
    # math is ten times faster than numpy on a single time; numpy serves a batch
    if isinstance(phase, float):
        return math.sin(phase), math.cos(phase)
    return np.sin(phase), np.cos(phase)


def _sine(t, p):
    a, w = p["amplitude"], p["omega"]
    sin, cos = _sin_cos(w * (t - p["t_shift"]))
    return (a * sin + p["offset"], a * w * cos, -a * w * w * sin)


def _step(t, p):
    # quintic smoothstep 10 s^3 - 15 s^4 + 6 s^5: continuous position, velocity and acceleration
    span = p["x_end"] - p["x_start"]
    s = clip((t - p["t_step"]) / p["rise_time"], 0.0, 1.0)
    shape = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    slope = 30.0 * s * s * (1.0 - s) ** 2 / p["rise_time"]
    curve = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / p["rise_time"] ** 2
    return (p["x_start"] + span * shape, span * slope, span * curve)


_BOUNDS = {
    "sine": {
        "amplitude": Bound("sine amplitude", "m"),
        "offset": Bound("sine offset", "m"),
        "omega": Bound("sine angular frequency", "rad/s"),
        "t_shift": Bound("sine time shift", "s"),
    },
    "step": {
        "x_start": Bound("step start position", "m"),
        "x_end": Bound("step end position", "m"),
        "t_step": Bound("step start time", "s"),
        "rise_time": Bound("step rise time", "s", lower=0.0, lower_open=True),
    },
}


def reference(shape="sine", *, amplitude=0.015, offset=0.023, omega=0.5 * math.pi,
              t_shift=1.0, x_start=0.02, x_end=0.03, t_step=1.0, rise_time=0.5,
              name="reference"):
    r"""Reference trajectory source with analytic velocity and acceleration.

    Parameters
    ----------
    shape : {"sine", "step"} or callable, default "sine"
        ``"sine"``: eq. 54 by default. ``"step"``: a smooth (quintic) step.
        A callable ``f(t) -> (x_ref, v_ref, a_ref)`` [m, m/s, m/s^2] gives a
        user trajectory; it must supply its own derivatives.
    amplitude, offset : float, default 0.015, 0.023
        Sine amplitude and offset [m].
    omega : float, default pi/2
        Sine angular frequency [rad/s].
    t_shift : float, default 1.0
        Sine time shift [s].
    x_start, x_end : float, default 0.02, 0.03
        Step start and end positions [m].
    t_step : float, default 1.0
        Time at which the step starts [s].
    rise_time : float, default 0.5
        Duration of the step [s], > 0.
    name : str, default "reference"
        Block name; parameters are ``"<name>.amplitude"``, ...

    Returns
    -------
    control.NonlinearIOSystem
        Source block with no inputs and outputs ``x_ref`` [m], ``v_ref``
        [m/s], ``a_ref`` [m/s^2].

    Notes
    -----
    The sine (eq. 54, where the paper writes x for x_ref) is

    .. math::

        x_{ref}(t) = A \sin(\omega (t - t_s)) + x_0, \quad
        A = 0.015\,\mathrm{m},\ \omega = \pi/2\,\mathrm{rad/s},\
        t_s = 1\,\mathrm{s},\ x_0 = 0.023\,\mathrm{m}

    The step is x_start + (x_end - x_start) (10 s^3 - 15 s^4 + 6 s^5) with
    s = clip((t - t_step) / rise_time, 0, 1), so position, velocity and
    acceleration are continuous.

    Examples
    --------
    >>> from pmctl import reference
    >>> ref = reference()
    >>> [round(float(y), 4) for y in ref.output(2.0, [], [])]   # x_ref, v_ref, a_ref at the crest
    [0.038, 0.0, -0.037]
    """
    if callable(shape):
        info = BlockInfo(name=name, role="reference", feedthrough=False, elementwise=False)
        defaults = {}

        def outfcn(t, state, u, params):
            return np.asarray(shape(t), dtype=float).reshape(3)
    else:
        check_choice("reference shape", shape, REFERENCE_SHAPES)
        every = {"amplitude": amplitude, "offset": offset, "omega": omega, "t_shift": t_shift,
                 "x_start": x_start, "x_end": x_end, "t_step": t_step, "rise_time": rise_time}
        info = BlockInfo(name=name, role="reference", bounds=_BOUNDS[shape], feedthrough=False)
        defaults = {k: every[k] for k in info.bounds}
        evaluate = _sine if shape == "sine" else _step

        def outfcn(t, state, u, params):
            # in a batch some of the three may vary per member and others not
            return np.array(np.broadcast_arrays(*evaluate(t, info.local(params))))

    return make_block(None, outfcn, info=info, defaults=defaults, inputs=[],
                      outputs=["x_ref", "v_ref", "a_ref"])
