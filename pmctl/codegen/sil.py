"""Software in the loop: the compiled controller in place of the Python digital blocks.

:func:`simulate_sil` is the sample loop of :func:`pmctl.sampled.simulate_sampled`
(its reference implementation, step for step, with its helpers) in which the
controller and observer blocks are not evaluated in Python: at every sample the
compiled ``<prefix>_step`` reads what they would read (the sensor's reading,
the reference) and its pressure and estimate are held until the next sample.
Their states live in the C state and pass through the loop's state vector as the
Python blocks' do, so both runs see the same numbers.
"""

from __future__ import annotations

import ctypes
import math

import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from .._block import check_params
from ..engine import CompiledLoop
from ..sampled import _plant_x_index
from ..simulate import SimulationError, _positive, rest_state
from .blocks import controller_parts

__all__ = ["simulate_sil"]

_MEASURED = ("x", "v", "x_ref", "v_ref", "a_ref")


def _check_match(compiled, sys, params, Ts):
    """The C parameters for this run: the compiled ones, with the run's overrides."""
    code = compiled.code
    parts = controller_parts(sys, params=params)
    names = tuple(p.name for p in parts)
    if names != code.blocks:
        raise ValueError(f"the compiled controller replaces blocks {list(code.blocks)}, but the "
                         f"loop's controller and observer are {list(names)}")
    for part in parts:
        if dict(part.info.options) != code.options[part.name]:
            raise ValueError(f"block {part.name!r} is built with {dict(part.info.options)}, the "
                             f"compiled code with {code.options[part.name]}")
    run = compiled._Params.from_buffer_copy(compiled._params)
    expected = compiled._real(Ts)       # Ts rounded as the C code stores it
    if run.Ts != expected.value:
        raise ValueError(f"sample period Ts = {Ts:g} s differs from the compiled controller's "
                         f"Ts = {run.Ts:g} s")
    for part in parts:
        for local, value in part.local.items():
            key = f"{part.name}.{local}"
            holder = getattr(run, part.name)
            if params and key in params:
                setattr(holder, local, value)
            expected.value = value
            if getattr(holder, local) != expected.value:
                raise ValueError(
                    f"the compiled controller's {key} = {getattr(holder, local)!r} differs from "
                    f"the loop's {value!r}: generate the code again, or set it with "
                    "compiled.set_params or params=")
    return run


def simulate_sil(compiled, sys, T=10.0, *, Ts=0.01, sensor=None, x0=None, params=None,
                 method="LSODA", rtol=1e-10, atol=1e-12):
    """Simulate ``sys`` sampled every ``Ts`` with ``compiled`` as its controller and observer.

    Parameters
    ----------
    compiled : CompiledController
        From :func:`~pmctl.codegen.build`.
    sys : control.InterconnectedSystem
        The loop whose controller (and observer) the code was generated from.
    T : float, default 10.0
        End time [s].
    Ts : float, default 0.01
        Sample period [s]; must be the compiled one.
    sensor : PositionSensor, optional
        What the controller reads as ``x`` and ``v``.
    x0 : array, optional
        Initial state; default :func:`~pmctl.rest_state`.
    params : mapping, optional
        Overrides keyed like ``sys.params``; those of the controller and observer
        are applied to the C parameters of this run as well.
    method : str, default "LSODA"
        ``solve_ivp`` method between samples.
    rtol, atol : float, default 1e-10, 1e-12
        Its tolerances.

    Returns
    -------
    control.TimeResponseData
        As :func:`pmctl.sampled.simulate_sampled`'s, with ``controller_inputs``
        (structured array: ``time`` and the C inputs) and ``controller_status``.

    Raises
    ------
    ValueError
        If the loop's controller and observer are not those the code was
        generated from, with the same parameters (after ``params``) and Ts.
    """
    T = _positive("end time T", T, "s")
    Ts = _positive("sample period Ts", Ts, "s")
    check_params(sys, params)
    run_params = _check_match(compiled, sys, params, Ts)
    loop = CompiledLoop(sys)
    sys = loop.sys
    code = compiled.code
    steps = {s.block.name: s for s in loop._order}
    digital_steps = [steps[n] for n in code.blocks]
    # where each C state lives in the loop's state vector
    slots = [(key, steps[key.partition(".")[0]].states.start
              + steps[key.partition(".")[0]].block.state_labels.index(key.partition(".")[2]))
             for key in code.states]
    x = rest_state(sys, params) if x0 is None else np.array(x0, dtype=float).reshape(-1)
    loop.bind(params)
    if sensor is not None:
        sensor.reset()
    u_ext = np.zeros(sys.ninputs)
    analog_states = np.ones(sys.nstates, bool)
    for step in digital_steps:
        analog_states[step.states] = False
    n_samples = math.ceil(T / Ts - 1e-9) + 1
    times = Ts * np.arange(n_samples)
    outputs = np.zeros((sys.noutputs, n_samples))
    states = np.zeros((sys.nstates, n_samples))
    read = np.zeros(n_samples, dtype=[("time", float)] + [(k, float) for k in _MEASURED])
    status = np.zeros(n_samples, dtype=int)
    plant_x = _plant_x_index(loop)
    state, inputs, out = compiled._State(), compiled._Inputs(), compiled._Outputs()
    refs = [ctypes.byref(o) for o in (state, run_params, inputs, out)]
    held_values = {"P": 0.0, "d_hat": 0.0}
    for k, t in enumerate(times):
        measured = None
        if sensor is not None and plant_x is not None:
            measured = sensor.measure(float(x[plant_x]), Ts)
        held = _held(digital_steps, code, held_values)
        y = loop._outputs(t, x, u_ext, loop._order, held=held)
        signals = _read(digital_steps, y, u_ext, measured)
        for key in _MEASURED:
            setattr(inputs, key, signals[key])
        read[k] = (t, *(getattr(inputs, key) for key in _MEASURED))
        if k == 0:
            compiled._init(refs[0], refs[1], refs[2])
        for key, where in slots:        # the digital states, as the loop holds them
            setattr(getattr(state, key.partition(".")[0]), key.partition(".")[2], x[where])
        status[k] = compiled._step(*refs)
        held_values = {name: getattr(out, name) for name in code.outputs}
        held = _held(digital_steps, code, held_values)
        u_all = np.zeros(loop._nin)
        y = loop._outputs(t, x, u_ext, loop._order, held=held)
        for step in loop._order:
            u_all[step.inputs] = _inputs(step, y, u_ext, measured, digital_steps)
        outputs[:, k] = sys.output_map @ np.concatenate([y[:-1], u_all])
        states[:, k] = x
        if k == n_samples - 1:
            break
        for key, where in slots:        # the forward-Euler step the C code made
            x[where] = getattr(getattr(state, key.partition(".")[0]), key.partition(".")[2])

        def rhs(tt, xx, held=held):
            dx = loop.rhs_held(tt, xx, u_ext, held)
            dx[~analog_states] = 0.0
            return dx

        soln = solve_ivp(rhs, (t, times[k + 1]), x, method=method, rtol=rtol, atol=atol)
        if not soln.success or not np.all(np.isfinite(soln.y[:, -1])):
            raise SimulationError(f"simulation of {sys.name!r} between samples at "
                                  f"t = {t:.4g} s failed: {soln.message}")
        x = soln.y[:, -1].copy()
    resp = ct.TimeResponseData(
        times, outputs, states, np.zeros((sys.ninputs, n_samples)), params=params,
        issiso=sys.issiso(), output_labels=sys.output_labels, input_labels=sys.input_labels,
        state_labels=sys.state_labels, sysname=sys.name,
        title=f"Sampled-data response for {sys.name} (Ts = {Ts:g} s), compiled controller")
    resp.controller_inputs = read
    resp.controller_status = status
    return resp


def _held(digital_steps, code, values):
    """Held outputs of the digital blocks: P of the controller, d_hat of the observer."""
    held = {id(digital_steps[0]): np.array([values["P"]])}
    if len(digital_steps) == 2:
        held[id(digital_steps[1])] = np.array([values["d_hat"]])
    return held


def _inputs(step, y, u_ext, measured, digital_steps):
    u = step.gather(y, u_ext)
    if measured is not None and any(step is d for d in digital_steps):
        for label, value in zip(("x", "v"), measured, strict=True):
            if label in step.block.input_labels:
                u[step.block.input_labels.index(label)] = value
    return u


def _read(digital_steps, y, u_ext, measured):
    """The measurement and reference the digital blocks read (a_ref = 0 if none reads it)."""
    signals = dict.fromkeys(_MEASURED, 0.0)
    for step in reversed(digital_steps):     # the controller's reading wins
        u = _inputs(step, y, u_ext, measured, digital_steps)
        signals.update((label, float(u[i])) for i, label in enumerate(step.block.input_labels)
                       if label in signals)
    return signals
