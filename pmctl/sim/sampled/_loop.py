"""The one sampled-data loop of every engine, with a pluggable digital part.

At every sample t_k = k Ts, :func:`run_sampled` reads the sensor, asks the
*digital part* for its sample pass (the outputs it holds over [t_k, t_k+1)
and every block's inputs), records the outputs and states, lets the digital
part advance its states to z_k+1, and has the engine integrate the continuous
blocks to t_k+1 with the held outputs.

A digital part has

* ``steps``: the loop's steps (:class:`pmctl.sim.engine.CompiledLoop`) it runs in
  place of; their outputs are held between samples, their states frozen;
* ``sample(k, t, x, u_ext, measured)``: the sample pass at sample ``k``, with
  ``measured`` = (x, v) read by the sensor or None; returns
  ``(held, u_all, y)`` as :func:`sample_pass`;
* ``advance(t, x, u_all, Ts)``: writes z_k+1 into the loop's state ``x``;
* ``finish(resp)``: the response, with whatever the part adds to it.

:class:`DigitalBlocks` is the Python digital blocks (by default the
controller and observer): evaluated at the sample, forward Euler on their
states. A ``digital=`` object with a method
``sampled_part(loop, Ts=, params=, sample_pass=)`` supplies its own part, and
is handed :func:`sample_pass` to evaluate the loop's other blocks:
:class:`pmctl.codegen.CompiledController` does, with the compiled step in place
of the Python blocks.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from ...blocks._block import check_params
from ...blocks._checks import check_positive
from ..engine import CompiledLoop
from ..simulate import SimulationError, rest_state


def plant_x_index(loop):
    """Flat state index of the plant's ``x``, if the loop has a pmctl plant."""
    for step in loop._order:
        if getattr(getattr(step.block, "pmctl_block", None), "role", None) == "plant":
            return step.states.start + step.block.state_labels.index("x")
    return None


def digital_names(sys, digital):
    """Names of the blocks run at the samples: ``digital``, or the controllers and observers."""
    if digital is None:
        return [b.name for b in sys.syslist
                if getattr(getattr(b, "pmctl_block", None), "role", None) in ("controller",
                                                                              "observer")]
    names = [b.name for b in sys.syslist]
    unknown = [d for d in digital if d not in names]
    if unknown:
        raise ValueError(f"no block {unknown[0]!r} to run digitally; blocks are {names}")
    return list(digital)


def sample_pass(loop, t, x, u_ext, digital_steps, measured, held=None):
    """Evaluate every block once at a sample; digital blocks read the sensor if given.

    ``x`` is the loop's state, (nstates,) or (nstates, N) for N members;
    ``measured`` the sensor's (x, v), or None. A digital block whose step is
    in ``held`` (``{id(step): outputs}``) outputs those values instead of
    being evaluated.

    Returns the held outputs of the digital blocks, every block's inputs after
    the whole pass (what the digital states are updated with), and all outputs.
    """
    batch = x.ndim > 1
    digital = {id(s) for s in digital_steps}

    def inputs(step, y):
        u = step.gather(y, u_ext)
        if measured is not None and id(step) in digital:
            for label, value in zip(("x", "v"), measured, strict=True):
                if label in step.block.input_labels:
                    u[step.block.input_labels.index(label)] = value
        return u

    y = np.zeros((loop._nout + 1, *x.shape[1:]))
    for step in loop._order:
        block = step.block
        if held is not None and id(step) in held:
            y[step.outputs] = held[id(step)]
            continue
        value = (block.outfcn(t, x[step.states], inputs(step, y), block._current_params)
                 if block.outfcn is not None else x[step.states][:block.noutputs])
        y[step.outputs] = np.asarray(value).reshape(block.noutputs, -1) if batch else value
    u_all = np.zeros((loop._nin, *x.shape[1:]))
    for step in loop._order:     # inputs once all outputs are known (a block's input may
        u_all[step.inputs] = inputs(step, y)      # come from a block evaluated after it)
    return {id(step): y[step.outputs].copy() for step in digital_steps}, u_all, y


class DigitalBlocks:
    """The Python digital blocks of a loop: evaluated at the samples, forward Euler between.

    Parameters
    ----------
    loop : pmctl.sim.engine.CompiledLoop
        The compiled loop.
    names : list of str
        The blocks run at the samples.

    Notes
    -----
    At t_k the blocks' outputs are computed and held; their states advance by
    z_k+1 = z_k + Ts f(t_k, z_k, u_k). Works on one state (nstates,) or on a
    batch (nstates, N).
    """

    def __init__(self, loop, names):
        self.loop = loop
        self.steps = [s for s in loop._order if s.block.name in set(names)]

    def sample(self, k, t, x, u_ext, measured):
        """The sample pass of :func:`sample_pass` (``k`` unused)."""
        return sample_pass(self.loop, t, x, u_ext, self.steps, measured)

    def advance(self, t, x, u_all, Ts):
        """Forward Euler on the digital states, in place."""
        for step in self.steps:
            if step.block.nstates:
                x[step.states] = x[step.states] + Ts * np.asarray(step.block.updfcn(
                    t, x[step.states], u_all[step.inputs], step.block._current_params))

    def finish(self, resp):
        """The response as it is."""
        return resp


def digital_part(loop, digital, *, Ts, params):
    """The digital part for ``simulate_sampled(..., digital=digital)``."""
    if hasattr(digital, "sampled_part"):       # e.g. compiled code (pmctl.codegen)
        return digital.sampled_part(loop, Ts=Ts, params=params, sample_pass=sample_pass)
    return DigitalBlocks(loop, digital_names(loop.sys, digital))


def run_sampled(sys, T, Ts, digital, sensor, x0, params, between):
    """The sampled loop: ``between(loop, steps)`` gives the engine's integrator of an interval.

    The integrator is called as ``interval(t_k, t_k+1, x, held)`` and returns
    ``(x_k+1, ok, message)``; ``steps`` are the digital part's.
    """
    T = check_positive("end time T", T, "s")
    Ts = check_positive("sample period Ts", Ts, "s")
    check_params(sys, params)
    loop = CompiledLoop(sys)
    sys = loop.sys
    part = digital_part(loop, digital, Ts=Ts, params=params)
    interval = between(loop, part.steps)
    x = rest_state(sys, params) if x0 is None else np.array(x0, dtype=float).reshape(-1)
    loop.bind(params)
    if sensor is not None:
        sensor.reset()
    u_ext = np.zeros(sys.ninputs)
    n_samples = math.ceil(T / Ts - 1e-9) + 1
    times = Ts * np.arange(n_samples)
    outputs = np.zeros((sys.noutputs, n_samples))
    states = np.zeros((sys.nstates, n_samples))
    plant_x = plant_x_index(loop)
    for k, t in enumerate(times):
        measured = None
        if sensor is not None and plant_x is not None:
            measured = sensor.measure(float(x[plant_x]), Ts)
        held, u_all, y = part.sample(k, t, x, u_ext, measured)
        outputs[:, k] = sys.output_map @ np.concatenate([y[:-1], u_all])
        states[:, k] = x
        if k == n_samples - 1:
            break
        part.advance(t, x, u_all, Ts)
        x_next, ok, message = interval(t, times[k + 1], x, held)
        if not ok or not np.all(np.isfinite(x_next)):
            raise SimulationError(f"simulation of {sys.name!r} between samples at "
                                  f"t = {t:.4g} s failed: {message}")
        x = np.array(x_next, dtype=float)
    return part.finish(ct.TimeResponseData(
        times, outputs, states, np.zeros((sys.ninputs, n_samples)), params=params,
        issiso=sys.issiso(), output_labels=sys.output_labels, input_labels=sys.input_labels,
        state_labels=sys.state_labels, sysname=sys.name,
        title=f"Sampled-data response for {sys.name} (Ts = {Ts:g} s)"))
