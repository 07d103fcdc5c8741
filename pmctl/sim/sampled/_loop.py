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
controller and observer): evaluated at the sample, their states stepped to
the next sample exactly for held inputs where the block allows it (the
observer's ``discretisation="zoh"``), else by forward Euler
(``pmctl.blocks._block.hold_factors``). A ``digital=`` object with a method
``sampled_part(loop, Ts=, params=, sample_pass=)`` supplies its own part, and
is handed :func:`sample_pass` to evaluate the loop's other blocks:
:class:`pmctl.codegen.CompiledController` does, with the compiled step in place
of the Python blocks.

With ``Ts_inner`` (a pneumatic drive's pressure controller sampled faster than the
outer controller, Ts = m Ts_inner), an *inner part* runs between two outer samples:
at each t_k + j Ts_inner it reads the outer part's held command and the loop's
signals, holds its own outputs (the spool command) and steps its states over
Ts_inner, and the engine integrates the continuous blocks over [t_k + j Ts_inner,
t_k + (j + 1) Ts_inner). :class:`~pmctl.sim.sampled._digital.InnerBlocks` is the
Python pressure controller; a ``digital_inner=`` object with a method
``sampled_inner_part(loop, Ts=, params=, sample_pass=)`` supplies its own
(:class:`pmctl.codegen.CompiledPressureController`).
"""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np

from ...blocks._block import check_params
from ...blocks._checks import check_positive
from ...blocks.stability import SamplingMarginWarning, UnanalysableLoop, check_sampled_stability
from ..engine import CompiledLoop
from ..simulate import SimulationError, rest_state
from ._digital import (
    DigitalBlocks,
    InnerBlocks,
    digital_names,
    inner_names,
    plant_x_index,
    sample_pass,
)
from .supervised import SupervisedBlocks


def digital_part(loop, digital, *, Ts, params, safety=None):
    """The digital part for ``simulate_sampled(..., digital=digital, safety=safety)``."""
    if hasattr(digital, "sampled_part"):       # e.g. compiled code (pmctl.codegen)
        if safety is not None:
            raise ValueError("a compiled controller supervises itself with the safety "
                             "parameters it was generated with; leave safety= unset")
        return digital.sampled_part(loop, Ts=Ts, params=params, sample_pass=sample_pass)
    names = digital_names(loop.sys, digital)
    if safety is None or safety is False:
        return DigitalBlocks(loop, names)
    return SupervisedBlocks(loop, names, {} if safety is True else dict(safety), Ts)


def record(output_map, signals):
    """``output_map @ signals``, where a NaN signal reaches only the outputs it is wired to.

    A matrix product spreads a NaN (a sensor drop-out) to every output, since 0 NaN is NaN.
    """
    with np.errstate(invalid="ignore"):         # 0 inf, set to 0 just below
        terms = output_map * signals
    terms[output_map == 0] = 0.0
    return terms.sum(axis=1)


def _check_stability(sys, Ts, params, refuse):
    """The stability check of ``simulate_sampled``: raise, or warn, for an unstable Ts."""
    try:
        check_sampled_stability(sys, Ts=Ts, params=params)
    except UnanalysableLoop:
        return              # a loop the linearisation does not cover runs unchecked
    except ValueError as exc:
        if refuse:
            raise
        warnings.warn(str(exc), SamplingMarginWarning, stacklevel=4)


def inner_rate(Ts, Ts_inner, digital_inner):
    """Outer samples per inner one, m = Ts / Ts_inner (None without ``Ts_inner``), checked."""
    if Ts_inner is None:
        if digital_inner is not None:
            raise ValueError("digital_inner= runs a pressure controller every Ts_inner: give "
                             "Ts_inner= as well")
        return None
    Ts_inner = check_positive("inner sample period Ts_inner", Ts_inner, "s")
    ratio = round(Ts / Ts_inner)
    if ratio < 1 or abs(ratio * Ts_inner - Ts) > 1e-9 * Ts:
        raise ValueError(f"Ts_inner = {Ts_inner:g} s must divide Ts = {Ts:g} s into a whole "
                         f"number of inner samples (Ts / Ts_inner = {Ts / Ts_inner:.6g})")
    return ratio


def _inner_part(loop, digital, digital_inner, Ts_inner, params):
    """The inner part of ``simulate_sampled(..., Ts_inner=, digital_inner=)``."""
    names = inner_names(loop.sys, digital)
    if digital_inner is None:
        return InnerBlocks(loop, names)
    if hasattr(digital_inner, "sampled_inner_part"):   # e.g. compiled code (pmctl.codegen)
        return digital_inner.sampled_inner_part(loop, Ts=Ts_inner, params=params,
                                                sample_pass=sample_pass)
    raise ValueError(f"digital_inner must be a compiled pressure controller "
                     f"(pmctl.codegen.build of its generated code) or None, got "
                     f"{digital_inner!r:.80}")


def _check_inner_stability(sys, Ts_inner, params, refuse):
    """The nominal sampled pressure loop of every pressure controller at Ts_inner."""
    from ...codegen.pressure import check_pressure_sampling  # noqa: PLC0415

    merged = {**sys.params, **dict(params or {})}
    for name in inner_names(sys, None):
        try:
            check_pressure_sampling(merged[f"{name}.kp"], merged[f"{name}.ki"], Ts_inner)
        except ValueError as exc:
            if refuse:
                raise
            warnings.warn(f"pressure controller {name!r}: {exc}", SamplingMarginWarning,
                          stacklevel=5)


def _check_sampling(sys, Ts, Ts_inner, params, check_stability):
    """The stability checks of ``simulate_sampled(..., check_stability=)``."""
    if check_stability not in ("warn", True, False):
        raise ValueError(f"check_stability must be 'warn', True or False, got "
                         f"{check_stability!r}")
    if check_stability:
        _check_stability(sys, Ts, params, refuse=check_stability is True)
        if Ts_inner is not None:
            _check_inner_stability(sys, Ts_inner, params, refuse=check_stability is True)


def _not_finite(sys, finite, t1):
    """The reason of an interval whose end state is not finite: which states ran away."""
    names = [sys.state_labels[i] for i in np.flatnonzero(~finite)]
    shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
    return (f"state{'s' if len(names) > 1 else ''} {shown} not finite by t = {t1:.4g} s "
            "(the loop diverges: a gain too large for the sample period?)" if names
            else "the integrator gave no reason")


def run_sampled(sys, T, Ts, digital, sensor, x0, params, between, *, safety=None,
                check_stability="warn", Ts_inner=None, digital_inner=None):
    """The sampled loop: ``between(loop, steps)`` gives the engine's integrator of an interval.

    The integrator is called as ``interval(t0, t1, x, held)`` and returns
    ``(x(t1), ok, message)``; ``steps`` are the digital parts' (the outer, then the
    inner with ``Ts_inner``).
    """
    T = check_positive("end time T", T, "s")
    Ts = check_positive("sample period Ts", Ts, "s")
    ratio = inner_rate(Ts, Ts_inner, digital_inner)
    check_params(sys, params)
    _check_sampling(sys, Ts, Ts_inner, params, check_stability)
    loop = CompiledLoop(sys)
    sys = loop.sys
    part = digital_part(loop, digital, Ts=Ts, params=params, safety=safety)
    inner = (None if ratio is None
             else _inner_part(loop, digital, digital_inner, float(Ts_inner), params))
    interval = between(loop, part.steps + (inner.steps if inner is not None else []))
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
    def integrate(t0, t1, x, held):
        x_next, ok, message = interval(t0, t1, x, held)
        finite = (np.isfinite(np.asarray(x_next, dtype=float)) if x_next is not None
                  else np.zeros(sys.nstates, dtype=bool))
        if not ok or not finite.all():
            raise SimulationError(f"simulation of {sys.name!r} between samples at "
                                  f"t = {t0:.4g} s failed: "
                                  f"{message or _not_finite(sys, finite, t1)}")
        return np.array(x_next, dtype=float)

    for k, t in enumerate(times):
        measured = None
        if sensor is not None and plant_x is not None:
            measured = sensor.measure(float(x[plant_x]), Ts)
        held, u_all, y = part.sample(k, t, x, u_ext, measured)
        if inner is not None:
            # the inner part's first sample of the period, and the record with its outputs
            held_inner, u_inner = inner.sample(k * ratio, t, x, u_ext, held)
            _, u_rec, y_rec = sample_pass(loop, t, x, u_ext, part.steps, measured,
                                          {**held, **held_inner})
            outputs[:, k] = record(sys.output_map, np.concatenate([y_rec[:-1], u_rec]))
        else:
            outputs[:, k] = record(sys.output_map, np.concatenate([y[:-1], u_all]))
        states[:, k] = x
        if k == n_samples - 1:
            break
        part.advance(t, x, u_all, Ts)
        if inner is None:
            x = integrate(t, times[k + 1], x, held)
            continue
        for j in range(ratio):
            t0 = t + j * Ts_inner
            if j:
                held_inner, u_inner = inner.sample(k * ratio + j, t0, x, u_ext, held)
            inner.advance(t0, x, u_inner, Ts_inner)
            t1 = times[k + 1] if j == ratio - 1 else t + (j + 1) * Ts_inner
            x = integrate(t0, t1, x, {**held, **held_inner})
    if inner is not None:
        part = _Both(part, inner)
    return part.finish(ct.TimeResponseData(
        times, outputs, states, np.zeros((sys.ninputs, n_samples)), params=params,
        issiso=sys.issiso(), output_labels=sys.output_labels, input_labels=sys.input_labels,
        state_labels=sys.state_labels, sysname=sys.name,
        title=f"Sampled-data response for {sys.name} (Ts = {Ts:g} s)"))


class _Both:
    """The outer and the inner part's ``finish``, one after the other."""

    def __init__(self, outer, inner):
        self.outer, self.inner = outer, inner

    def finish(self, resp):
        return self.inner.finish(self.outer.finish(resp))
