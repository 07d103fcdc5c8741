"""The sampled batch with its continuous part compiled: every member at the same sample.

:func:`~pmctl.sim.sampled.batch.simulate_sampled_batch` runs here when the loop's
continuous part has a compiled form (:func:`pmctl.codegen.compile_continuous`). The
compiled code takes each member over an interval with its own DOP853 steps, so
all members can meet at every sample: one sample pass of the Python digital
blocks serves them all, then one call integrates them all to the next sample.

The compiled code runs without the interpreter lock, so the members of an
interval are shared out over threads, one member at a time. A member's numbers
do not depend on the others or on the number of threads.
"""

from __future__ import annotations

import numpy as np

__all__ = ["run_compiled"]


def run_compiled(run, X, code, threads):
    """Integrate the batch ``run`` (:class:`pmctl.sim.sampled.batch._Run`) from the states ``X``.

    Parameters
    ----------
    run : pmctl.sim.sampled.batch._Run
        The batch: its digital blocks, continuous part, record and tolerances.
    X : numpy.ndarray
        Initial states, (nstates, N); advanced in place.
    code : pmctl.codegen.CompiledContinuousPart
        The compiled continuous part.
    threads : int
        Threads the intervals are shared over.
    """
    from ...codegen.continuous import step_failure  # noqa: PLC0415 - codegen only where it runs

    live = np.arange(X.shape[1])
    run.bind(live)
    params = code.parameters(live.size)
    last = run.times.size - 1
    for k in range(last + 1):
        held, ok = run.sample(live, np.full(live.size, k), X)
        if not ok.all():
            live, X, params = live[ok], X[:, ok], params[ok]
        if not live.size or k == last:
            return
        xc = np.ascontiguousarray(X[code.rows].T)
        steps = np.zeros(live.size, np.int64)
        t0, t1 = run.times[k], run.times[k + 1]
        status = code.integrate(t0, t1, xc, np.ascontiguousarray(
            run.part.hold(held, live.size).T), params, rtol=run.rtol, atol=run.atol,
            max_step=run.max_step, h_min=run.h_min, steps=steps, threads=threads)
        X[code.rows] = xc.T
        run.steps[live] += steps
        failed = status != 0
        if failed.any():
            for i in np.flatnonzero(failed):
                run.errors[live[i]] = step_failure(status[i], run.h_min, t0, t1)
            live, X, params = live[~failed], X[:, ~failed], params[~failed]
            if live.size:
                run.bind(live)
