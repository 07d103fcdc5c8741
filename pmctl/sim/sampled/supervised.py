"""The supervised digital part: the generated C code's fault handling, in Python.

``simulate_sampled(loop, safety=...)`` runs the loop's controller and observer
as ``pmctl.sim.sampled._digital.DigitalBlocks`` does, but checks every sample
as the generated ``<prefix>_step`` does (:mod:`pmctl.blocks.safety`): a sample
whose inputs are not finite or not plausible, or where the law is undefined,
holds the last outputs and does not step the states (``HELD``); a step that
leaves a non-finite output or state, or ``held_max`` rejections in a row, latch
``FAULT`` and the safe pressure. Every comparison is the C code's, in the same
order, so that a run with the compiled controller (``digital=compiled``) and
this one give the same pressures, statuses and causes on any fault sequence.
"""

from __future__ import annotations

import math

import numpy as np

from ...blocks.safety import CAUSES, STATUS, safety_limits
from ...codegen.blocks import step_inputs
from ._digital import DigitalBlocks, sample_pass

__all__ = ["SupervisedBlocks"]

_OK, _HELD, _FAULT = (next(c for c, (n, _) in STATUS.items() if n == name)
                      for name in ("OK", "HELD", "FAULT"))
_CAUSE = {name: code for code, (name, _) in CAUSES.items()}


class SupervisedBlocks:
    """The Python digital blocks with the checks and the fault latch of the generated code.

    Parameters
    ----------
    loop : pmctl.sim.engine.CompiledLoop
        The compiled loop.
    names : list of str
        The blocks run at the samples: one controller with outputs ``P`` and
        limits ``P_min``, ``P_max``, and at most one observer.
    limits : mapping
        Supervision limits for :func:`~pmctl.blocks.safety.safety_limits`
        (``{}`` for the defaults at this Ts).
    Ts : float
        Sample period [s].

    Notes
    -----
    The response gets ``controller_status`` and ``controller_cause`` per
    sample, as a compiled controller's does.
    """

    def __init__(self, loop, names, limits, Ts):
        self.inner = DigitalBlocks(loop, names)
        self.loop, self.steps, self.Ts = loop, self.inner.steps, Ts
        roles = [getattr(s.block, "pmctl_block", None) for s in self.steps]
        controllers = [s for s, r in zip(self.steps, roles, strict=True)
                       if r is not None and r.role == "controller"]
        if len(controllers) != 1 or "P_min" not in controllers[0].block.pmctl_block.bounds:
            raise ValueError("safety= supervises one controller block with pressure limits "
                             f"P_min, P_max; the digital blocks are {list(names)}")
        self.controller = controllers[0]
        self.observer = next((s for s in self.steps if s is not self.controller), None)
        self.limits_given = dict(limits)
        self.status, self.cause_record = [], []
        self._next = None
        # what the outputs hold before init: read the first sample's inputs with them
        self.P, self.d_hat = 0.0, 0.0

    # --- the C code's state: held pressure and estimate, x_last, held, mode, cause
    def _start(self, signals):
        local = self.controller.block.pmctl_block.local(self.controller.block._current_params)
        self.P_min, self.P_max = float(local["P_min"]), float(local["P_max"])
        self.s = safety_limits(self.Ts, self.P_min, self.P_max, **self.limits_given)
        self.P, self.d_hat, self.held, self.mode = self.s["P_safe"], 0.0, 0, _OK
        self.cause = _CAUSE["NONE"]
        self.x_last = signals["x"]
        if self._plausible(signals) != _CAUSE["NONE"]:
            self.x_last = 0.0
            self._latch("BAD_START")

    def _latch(self, cause):
        self.mode, self.cause = _FAULT, _CAUSE[cause]
        self.P, self.d_hat = self.s["P_safe"], 0.0

    def _plausible(self, v):
        s = self.s
        if not all(math.isfinite(value) for value in v.values()):
            return _CAUSE["INPUT_NOT_FINITE"]
        if not (s["x_min"] <= v["x"] <= s["x_max"]):
            return _CAUSE["X_RANGE"]
        if not abs(v["v"]) <= s["v_max"]:
            return _CAUSE["V_RANGE"]
        if not abs(v["x"] - self.x_last) <= s["dx_max"] * (self.held + 1.0):
            return _CAUSE["X_JUMP"]
        if not (s["x_min"] <= v["x_ref"] <= s["x_max"] and abs(v["v_ref"]) <= s["v_max"]
                and abs(v["a_ref"]) <= s["a_max"]):
            return _CAUSE["REFERENCE"]
        return _CAUSE["NONE"]

    def _held(self):
        held = {id(self.controller): np.array([self.P])}
        if self.observer is not None:
            held[id(self.observer)] = np.array([self.d_hat])
        return held

    def _finite_states(self, x):
        return all(np.all(np.isfinite(x[s.states])) for s in self.steps)

    def sample(self, k, t, x, u_ext, measured):
        """The supervised sample pass: the C step's checks around the blocks' evaluation."""
        self._next = None
        _, u_all, _ = sample_pass(self.loop, t, x, u_ext, self.steps, measured, self._held())
        signals = step_inputs([s for s in (self.controller, self.observer) if s is not None],
                              u_all)
        if k == 0:
            self._start(signals)
        status = self._step(t, x, u_ext, measured, signals)
        self.status.append(status)
        self.cause_record.append(self.cause)
        return sample_pass(self.loop, t, x, u_ext, self.steps, measured, self._held())

    def _step(self, t, x, u_ext, measured, signals):
        if self.mode == _OK and not (self._finite_states(x) and math.isfinite(self.P)
                                     and math.isfinite(self.d_hat)
                                     and self.P_min <= self.P <= self.P_max):
            self._latch("STATE_NOT_FINITE")
        if self.mode != _OK:
            return _FAULT
        cause = self._plausible(signals)
        if cause == _CAUSE["NONE"]:
            try:
                held, u_all, _ = sample_pass(self.loop, t, x, u_ext, self.steps, measured)
            except (ValueError, ArithmeticError):
                cause = _CAUSE["LAW_UNDEFINED"]
        if cause == _CAUSE["NONE"]:
            x_next = np.array(x, dtype=float)
            with np.errstate(all="ignore"):
                self.inner.advance(t, x_next, u_all, self.Ts)
            P = float(held[id(self.controller)][0])
            d_hat = (float(held[id(self.observer)][0]) if self.observer is not None else 0.0)
            if not (math.isfinite(P) and math.isfinite(d_hat) and self._finite_states(x_next)
                    and self.P_min <= P <= self.P_max):
                self._latch("STATE_NOT_FINITE")
                return _FAULT
            self.P, self.d_hat, self._next = P, d_hat, x_next
            self.x_last, self.held, self.cause = signals["x"], 0, _CAUSE["NONE"]
            return _OK
        self.held += 1
        self.cause = cause
        if self.held >= self.s["held_max"]:
            self._latch("HELD_TOO_LONG")
            return _FAULT
        return _HELD

    def advance(self, t, x, u_all, Ts):
        """The digital states of the accepted sample (kept when it was held or faulted)."""
        if self._next is not None:
            for step in self.steps:
                x[step.states] = self._next[step.states]

    def finish(self, resp):
        """Add ``controller_status`` and ``controller_cause`` to the response."""
        resp.controller_status = np.array(self.status, dtype=int)
        resp.controller_cause = np.array(self.cause_record, dtype=int)
        return resp
