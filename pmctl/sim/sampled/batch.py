"""Many copies of a sampled-data loop at once: digital blocks at the samples, the rest in between.

:func:`simulate_sampled_batch` is to :func:`~pmctl.simulate_sampled` what
:func:`~pmctl.simulate_batch` is to :func:`~pmctl.simulate`: N members of
one loop, each with its own parameters (and sensor noise), as stacked arrays
through the same block functions. At every sample the digital blocks of all
members that reached it are evaluated together, exactly as one run evaluates
them (sensor reading, outputs held over the interval, the same step of their
states); between samples only the continuous part
(:class:`~pmctl.sim.sampled.fast.ContinuousPart`) is integrated.

Every member keeps its own time, sample index and step size: the intervals
are integrated with the Dormand-Prince 8(5,3) method (the coefficients and
the step-size control of ``solve_ivp(method="DOP853")``, restarted with its
initial-step rule after every sample), and a member moves on to its next
interval as soon as it has finished the current one, so a member that crosses
the friction's stiff zone at v = 0 takes many short steps without holding up
the others. (LSODA, which one run uses, keeps a history per system and cannot
be stacked; since the held pressure jumps at every sample it restarts at
every sample anyway, and on the paper's loop both methods need about 200
evaluations of the continuous part per sample for 1e-9 m.) A member's
arithmetic never mixes with another's, so its result does not depend on the
batch it is in.
"""

from __future__ import annotations

import math
import os

import numpy as np
from scipy.integrate import DOP853

from ...blocks._block import check_params, first_line
from ...blocks._checks import check_positive
from ..engine import CompiledLoop
from ..members import BatchResponse, _member_params
from ..simulate import rest_state
from ._compiled import run_compiled
from ._digital import DigitalBlocks, digital_names, plant_x_index
from .fast import ContinuousPart, compiled_part

__all__ = ["SAMPLED_BATCH_DEFAULTS", "simulate_sampled_batch"]

#: Default tolerances of :func:`simulate_sampled_batch`, on the continuous states
#: between samples (m, m/s, Pa, ...): on the paper's sampled loop every member then stays
#: within a few 1e-10 m of :func:`~pmctl.simulate_sampled` at its own parameters.
SAMPLED_BATCH_DEFAULTS = {"rtol": 1e-9, "atol": 1e-12}

_A, _B, _C, _E3, _E5 = DOP853.A, DOP853.B, DOP853.C, DOP853.E3, DOP853.E5
_STAGES = DOP853.n_stages
_EXPONENT = -1.0 / (DOP853.error_estimator_order + 1)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0


class _Sensor:
    """:class:`~pmctl.sim.sampled.PositionSensor` for N members, member i seeded by ``seeds[i]``."""

    def __init__(self, sensor, seeds, n_samples):
        self.sensor = sensor
        self.noise = np.zeros((seeds.size, n_samples))
        if sensor.noise:
            for i, seed in enumerate(seeds):
                # one draw per sample, as PositionSensor.measure takes them
                self.noise[i] = np.random.default_rng(int(seed)).normal(0.0, sensor.noise,
                                                                       n_samples)
        self.last = np.full(seeds.size, np.nan)
        self.v = np.zeros(seeds.size)

    def measure(self, members, k, x, Ts):
        s = self.sensor
        reading = x + self.noise[members, k]
        if s.resolution:
            reading = s.resolution * np.rint(reading / s.resolution)
        last = np.where(np.isnan(self.last[members]), reading, self.last[members])
        v = self.v[members] + Ts / (s.velocity_tau + Ts) * ((reading - last) / Ts
                                                             - self.v[members])
        self.v[members], self.last[members] = v, reading
        return reading, v


def _mean_square(values):
    """Mean square over the rows (the states) of each column (member), row by row."""
    total = values[0] ** 2
    for row in values[1:]:
        total = total + row**2
    return total / len(values)


def _rms(values):
    return np.sqrt(_mean_square(values))


def _combine(weights, K):
    """sum_j weights[j] K[j], term by term in j (never a reduction whose order depends on N)."""
    total = None
    for w, k in zip(weights, K, strict=False):
        if w:
            total = w * k if total is None else total + w * k
    return total


def simulate_sampled_batch(sys, params, T=10.0, *, Ts=0.01, digital=None, sensor=None,
                           seeds=None, x0=None, rtol=SAMPLED_BATCH_DEFAULTS["rtol"],
                           atol=SAMPLED_BATCH_DEFAULTS["atol"], max_step=None, h_min=1e-12,
                           compiled=None, threads=None):
    r"""Simulate N members of a sampled-data loop together, each with its own parameters.

    Parameters
    ----------
    sys : control.InterconnectedSystem
        A loop whose blocks work elementwise on arrays (all pmctl blocks do).
        External inputs are held at zero.
    params : mapping or list of dict
        ``{"plant.M": array of N values, ...}`` (scalars are shared), or a
        list of N override dicts, as for :func:`~pmctl.simulate_batch`.
    T : float, default 10.0
        End time [s].
    Ts : float, default 0.01
        Sample period [s] of the digital blocks; also the output interval.
    digital : list of str, optional
        Blocks run at the samples; default those with the role controller or
        observer.
    sensor : pmctl.sim.sampled.PositionSensor, optional
        What the digital blocks read as ``x`` and ``v``; default the true
        plant signals.
    seeds : array of int, optional
        Noise seed of each member (N values): member i reads the noise of
        ``numpy.random.default_rng(seeds[i])``, so it equals
        :func:`~pmctl.simulate_sampled` with that member's parameters
        and ``position_sensor(..., seed=seeds[i])``, whatever batch it is in.
        Default: every member uses ``sensor.seed``.
    x0 : array, optional
        Initial states, shape (nstates,) or (nstates, N); default each
        member's :func:`~pmctl.rest_state`.
    rtol, atol : float, default 1e-9, 1e-12
        Per-member tolerances of the steps between samples (RMS over the
        continuous states, as ``solve_ivp``; atol in the states' units).
    max_step : float, optional
        Largest step [s]; default none but the sample period.
    h_min : float, default 1e-12
        A member whose step falls below this [s] is stopped with an error.
    compiled : bool, optional
        True: the continuous part as compiled C (:func:`pmctl.codegen.compile_continuous`),
        an error if it has no compiled form; False: in Python; default compiled
        where it can be (its blocks are plant, friction and valve and a C
        compiler is found). Both integrate with DOP853 and its step-size control.
    threads : int, optional
        Threads the compiled part splits the members over (it runs without the
        interpreter lock; the result does not depend on the number); default
        one per core.

    Returns
    -------
    pmctl.sim.BatchResponse
        Outputs and states of every member at the samples t_k = k Ts (the
        outputs of a digital block at t_k are the values it holds over
        [t_k, t_k+1)). A member whose state went non-finite or whose step
        collapsed is NaN from then on, with its reason in ``errors``.

    Raises
    ------
    ValueError
        Bad arguments or parameters, or a block function that raises for one
        member (the batch as a whole stops, as in
        :func:`~pmctl.simulate_batch`).

    Notes
    -----
    For every member, over each interval t_k <= t < t_k+1,

    .. math::

        u_k = g(t_k, z_k, y(t_k)), \quad z_{k+1} = z_k + T_s f_d(t_k, z_k, y(t_k)),
        \quad \dot x_c = f_c(t, x_c, u_k)

    with the digital states z, their outputs u held, and the continuous
    states x_c integrated by DOP853 to the tolerances above.

    Examples
    --------
    >>> import numpy as np
    >>> from pmctl import closed_loop
    >>> from pmctl.sim.sampled.batch import simulate_sampled_batch
    >>> batch = simulate_sampled_batch(closed_loop("pbcndo"),
    ...                                {"plant.M": np.array([2.9, 3.0, 3.1])}, T=0.5)
    >>> batch.signal("x").shape
    (3, 51)
    """
    T = check_positive("end time T", T, "s")
    Ts = check_positive("sample period Ts", Ts, "s")
    max_step = Ts if max_step is None else check_positive("max_step", max_step, "s")
    for name, tol in (("rtol", rtol), ("atol", atol), ("h_min", h_min)):
        check_positive(name, tol, "")
    varied, n = _member_params(sys, params)
    check_params(sys, varied)
    loop = CompiledLoop(sys)
    scalar = [b.name for b in loop.sys.syslist
              if not getattr(getattr(b, "pmctl_block", None), "elementwise", True)]
    if scalar:
        raise ValueError(f"simulate_sampled_batch evaluates blocks on arrays of members at their "
                         f"own times; block {scalar[0]!r} wraps a user function of one time "
                         "(use simulate_sampled for each member)")
    if hasattr(digital, "sampled_part"):
        raise ValueError("simulate_sampled_batch runs the Python digital blocks; run a compiled "
                         "controller with simulate_sampled")
    digital = DigitalBlocks(loop, digital_names(loop.sys, digital))
    part = ContinuousPart(loop, [s.block.name for s in digital.steps])
    X = rest_state(sys, varied) if x0 is None else np.array(x0, dtype=float)
    if X.shape not in ((sys.nstates,), (sys.nstates, n)) or not np.all(np.isfinite(X)):
        raise ValueError(f"x0 must be finite with shape ({sys.nstates},) or ({sys.nstates}, {n}) "
                         f"({sys.state_labels}), got shape {X.shape}")
    X = np.broadcast_to(X.reshape(sys.nstates, -1), (sys.nstates, n)).copy()
    n_samples = math.ceil(T / Ts - 1e-9) + 1
    run = _Run(loop, digital, part, varied, n, Ts * np.arange(n_samples), Ts,
               (rtol, atol, max_step, h_min), plant_x_index(loop))
    if sensor is not None and run.plant_x is not None:
        seeds = np.full(n, sensor.seed) if seeds is None else np.asarray(seeds, dtype=int)
        if seeds.shape != (n,):
            raise ValueError(f"seeds must give one seed per member ({n}), got shape "
                             f"{seeds.shape}")
        run.sensor = _Sensor(sensor, seeds, n_samples)
    code = compiled_part(part, compiled)
    if code is None:
        run.integrate(X)
    else:
        run_compiled(run, X, code, (os.cpu_count() or 1) if threads is None
                     else max(1, int(threads)))
    return BatchResponse(run.times, run.outputs, run.states, list(sys.output_labels),
                         list(sys.state_labels), varied, run.errors, run.steps)


class _Run:
    """The state of a batch run: per member its sample index, time, step and held outputs."""

    def __init__(self, loop, digital, part, varied, n, times, Ts, tolerances, plant_x):
        self.loop, self.digital, self.part = loop, digital, part
        self.varied, self.times, self.Ts = varied, times, Ts
        self.rtol, self.atol, self.max_step, self.h_min = tolerances
        self.plant_x, self.sensor = plant_x, None
        self.rows = np.flatnonzero(part.states)          # continuous states: the error norm
        self.outputs = np.full((loop.noutputs, n, times.size), np.nan)
        self.states = np.full((loop.nstates, n, times.size), np.nan)
        self.errors, self.steps = [None] * n, np.zeros(n, int)

    def bind(self, members):
        return self.loop.binding({k: v[members] for k, v in self.varied.items()})

    def sample(self, members, k, X):
        """Sample pass for ``members`` at their sample indices ``k``: record, hold, Euler step.

        ``members`` must be bound (:meth:`bind`); ``X`` is updated in place. Returns
        the held outputs of the members that ran and a mask of those members: a
        member whose digital block raises (say H1 <= 0) fails alone, with the
        block's message, and the others stay bound.
        """
        measured = None
        if self.sensor is not None:
            measured = self.sensor.measure(members, k, X[self.plant_x], self.Ts)
        try:
            return self._pass(members, k, X, *self._outputs(k, X, measured)), np.ones(
                members.size, bool)
        except (ValueError, ArithmeticError):
            ok = self._members_that_run(members, k, X, measured)
        self.bind(members[ok])
        if not ok.any():
            return {}, ok
        X_ok = X[:, ok]
        held = self._pass(members[ok], k[ok], X_ok, *self._outputs(
            k[ok], X_ok, None if measured is None else [m[ok] for m in measured]))
        X[:, ok] = X_ok
        return held, ok

    def _outputs(self, k, X, measured):
        """Held outputs, all inputs and all outputs of the digital blocks' sample pass."""
        u_ext = np.zeros((self.loop.sys.ninputs, X.shape[1]))
        return self.digital.sample(k, self.times[k], X, u_ext, measured)

    def _pass(self, members, k, X, held, u_all, y):
        """Record the members' samples and advance their digital states (X in place)."""
        if members.size == self.outputs.shape[1] and np.all(k == k[0]):
            members, k = slice(None), k[0]      # every member at one sample: a plain copy
        self.outputs[:, members, k] = self.loop.sys.output_map @ np.concatenate([y[:-1], u_all])
        self.states[:, members, k] = X
        self.digital.advance(self.times[k], X, u_all, self.Ts)  # the digital states' step
        return held

    def _members_that_run(self, members, k, X, measured):
        """Mask of the members whose digital blocks evaluate, each tried on its own.

        A member whose blocks raise gets the first line of the message as its error.
        """
        ok = np.ones(members.size, bool)
        for i in range(members.size):
            one = slice(i, i + 1)
            self.bind(members[one])
            try:
                self._outputs(k[one], X[:, one],
                              None if measured is None else [m[one] for m in measured])
            except (ValueError, ArithmeticError) as exc:
                ok[i] = False
                self.errors[members[i]] = first_line(exc)
        return ok

    def start(self, t, X, Y, end):
        """The derivative at the start of an interval, and ``solve_ivp``'s initial step."""
        f0 = self.part.derivative(t, X, Y)
        r = self.rows
        if not r.size:                               # nothing moves between samples
            return f0, end - t
        scale = self.atol + np.abs(X[r]) * self.rtol
        d0, d1 = _rms(X[r] / scale), _rms(f0[r] / scale)
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.where(d1 > 0, d1, 1.0))
        h0 = np.minimum(h0, end - t)
        f1 = self.part.derivative(t + h0, X + h0 * f0, Y)
        d2 = _rms((f1[r] - f0[r]) / scale) / h0
        with np.errstate(divide="ignore"):
            h1 = np.where((d1 <= 1e-15) & (d2 <= 1e-15), np.maximum(1e-6, h0 * 1e-3),
                          (0.01 / np.maximum(d1, d2)) ** (-_EXPONENT))
        return f0, np.minimum.reduce([100 * h0, h1, end - t, np.full(t.shape, self.max_step)])

    def integrate(self, X):
        n = X.shape[1]
        live = np.arange(n)
        k = np.zeros(n, int)
        narrow = self.bind(live)
        held, ok = self.sample(live, k, X)
        if not ok.all():
            live, k, X = live[ok], k[ok], X[:, ok]
            narrow = self.bind(live)
            if not live.size:
                return
        Y = self.part.hold(held, live.size)
        t = np.zeros(live.size)
        F, h = self.start(t, X, Y, self.times[k + 1])
        rejected = np.zeros(live.size, bool)
        K = np.empty((_STAGES + 1, *X.shape))
        while live.size:
            end = self.times[k + 1]
            t_new = np.minimum(t + h, end)
            h = t_new - t
            K = K[:, :, :live.size]
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a diverging
                X_new = self._step(K, t, h, X, F, Y)     # member fails below, on its own
                error = self._error(K, h, X, X_new)
                accept = error < 1
                factor = np.where(error == 0, _MAX_FACTOR,
                                  np.minimum(_MAX_FACTOR, _SAFETY * error**_EXPONENT))
                shrink = np.where(np.isfinite(error),
                                  np.maximum(_MIN_FACTOR, _SAFETY * error**_EXPONENT), _MIN_FACTOR)
            factor = np.where(rejected, np.minimum(1.0, factor), factor)
            h = np.minimum(h * np.where(accept, factor, shrink), self.max_step)
            rejected = ~accept
            self.steps[live[accept]] += 1
            X = np.where(accept, X_new, X)
            F = np.where(accept, K[_STAGES], F)
            t = np.where(accept, t_new, t)
            arrived = accept & (t_new == end)
            failed = ~accept & ~(h >= self.h_min)             # NaN included
            for i in np.flatnonzero(failed):
                self.errors[live[i]] = (f"step size fell below {self.h_min:g} s at "
                                        f"t = {t[i]:.4g} s (error estimate {error[i]:.3g})")
            dead = np.zeros(live.size, bool)
            if arrived.any():
                idx = np.flatnonzero(arrived)
                k[idx] += 1
                self.bind(live[idx])            # the digital blocks of these members
                X_sub = X[:, idx]
                held, ok = self.sample(live[idx], k[idx], X_sub)
                X[:, idx] = X_sub
                dead[idx[~ok]] = True
                idx = idx[ok]
                going = k[idx] < self.times.size - 1
                if going.any():                 # their next interval starts afresh
                    j = idx[going]
                    if not going.all():
                        self.bind(live[j])
                        held = {key: v[:, going] for key, v in held.items()}
                    Y_sub = self.part.hold(held, j.size)
                    Y[:, j] = Y_sub
                    F[:, j], h[j] = self.start(t[j], X[:, j], Y_sub, self.times[k[j] + 1])
                    rejected[j] = False
                self.loop.use(narrow)
            done = failed | dead | (k >= self.times.size - 1)
            if done.any():
                keep = ~done
                live, k, t, h, X, F, Y, rejected = (live[keep], k[keep], t[keep], h[keep],
                                                    X[:, keep], F[:, keep], Y[:, keep],
                                                    rejected[keep])
                narrow = self.bind(live) if live.size else None

    def _step(self, K, t, h, X, F, Y):
        """One DOP853 step of every member (each with its own t and h); fills the stages K."""
        K[0] = F
        for s in range(1, _STAGES):
            K[s] = self.part.derivative(t + _C[s] * h, X + h * _combine(_A[s, :s], K), Y)
        X_new = X + h * _combine(_B, K)
        K[_STAGES] = self.part.derivative(t + h, X_new, Y)
        return X_new

    def _error(self, K, h, X, X_new):
        """DOP853's error norm per member, over the continuous states."""
        r = self.rows
        if not r.size:
            return np.zeros(h.shape)
        scale = self.atol + np.maximum(np.abs(X[r]), np.abs(X_new[r])) * self.rtol
        e5 = _mean_square(_combine(_E5, K)[r] / scale)
        e3 = _mean_square(_combine(_E3, K)[r] / scale)
        with np.errstate(invalid="ignore", divide="ignore"):
            error = np.abs(h) * e5 / np.sqrt(e5 + 0.01 * e3)
        return np.where((e5 == 0) & (e3 == 0), 0.0, error)
