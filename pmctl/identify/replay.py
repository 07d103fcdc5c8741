"""Replaying measured pressure into the muscle model: many parameter sets at once.

The dynamic fit simulates pmctl's own :func:`~pmctl.muscle_plant` block driven
by a record's pressure, for the current coefficients and for each of their
perturbations (the columns of a finite-difference Jacobian), and for several
records. All of them are *members* of one stacked state, integrated together
by the classical fourth-order Runge-Kutta method on each record's own sample
grid (each sample interval split into equal steps no longer than ``max_step``).
The pressure is taken as linear between samples, so every Runge-Kutta stage
sees the input exactly and the input's kinks fall on step boundaries; a step in
which the pressure crosses the spring law's breakpoint P* is split at the
crossing, where the law has a kink. The block function is
called on arrays of members, as in :mod:`pmctl.batch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..coefficients import spring_breakpoint
from ..plant import muscle_plant

__all__ = ["Replay", "replay"]


@dataclass(frozen=True)
class Replay:
    """Simulated contraction of every member at its record's sample times.

    Parameters
    ----------
    x : list of numpy.ndarray
        ``x[r]`` has shape (n_samples of record r, members of record r) [m].
    members : list of numpy.ndarray
        Indices (into the stacked members) of the members of each record.
    """

    x: list
    members: list


def replay(records, record_of_member, params, x0, v0, *, damping="velocity", max_step=1e-3):
    """Integrate the muscle plant for stacked members driven by their records' pressure.

    Parameters
    ----------
    records : list of dict
        Each with ``t`` [s] and ``P`` [Pa] arrays. With
        ``damping="pressure_rate"`` the plant's ``P_dot`` is the slope of the
        linear interpolant.
    record_of_member : array of int
        Which record drives each member.
    params : dict
        Plant parameters keyed like ``muscle_plant().params`` (``"plant.F0"``,
        ..., ``"plant.M"``), each a float or an array with one value per member.
    x0, v0 : array
        Initial contraction [m] and velocity [m/s] of each member at its
        record's first time.
    damping : str, default "velocity"
        Inflation/deflation rule of the plant (see :mod:`pmctl.model`).
    max_step : float, default 1e-3
        Longest Runge-Kutta step [s]; a longer sample interval is split.

    Returns
    -------
    Replay
        Contraction of each member at its record's sample times.
    """
    plant = muscle_plant(damping=damping)
    f = plant.updfcn
    record_of_member = np.asarray(record_of_member)
    n_members = record_of_member.size
    by_rate = damping == "pressure_rate"
    dt_max = max(float(np.max(np.diff(r["t"]))) for r in records)
    n_sub = max(1, math.ceil(dt_max / max_step - 1e-9))
    lengths = [r["t"].size for r in records]
    n_int = max(lengths) - 1
    # per record and interval (padded with zero-length intervals): start time, step, pressure
    t0 = np.zeros((n_int, len(records)))
    h = np.zeros_like(t0)
    p_start = np.zeros_like(t0)
    p_slope = np.zeros_like(t0)
    for i, rec in enumerate(records):
        t, P = rec["t"], rec["P"]
        k = t.size - 1
        t0[:k, i], h[:k, i] = t[:-1], np.diff(t) / n_sub
        p_start[:k, i], p_start[k:, i] = P[:-1], P[-1]
        p_slope[:k, i] = np.diff(P) / np.diff(t)
    X = np.array([np.asarray(x0, float), np.asarray(v0, float)])
    out = np.zeros((n_int + 1, n_members))
    out[0] = X[0]
    zeros = np.zeros(n_members)
    m = record_of_member
    p_star = np.broadcast_to(spring_breakpoint(
        {k: params[f"plant.{k}"] for k in ("Km0", "Km1", "Kn0", "Kn1")}), (n_members,))

    def rk4(X, ts, hs, pa, slope):
        def inputs(P):
            return np.array([P, zeros, slope]) if by_rate else np.array([P, zeros])
        pm, pb = pa + slope * (0.5 * hs), pa + slope * hs
        k1 = f(ts, X, inputs(pa), params)
        k2 = f(ts + 0.5 * hs, X + 0.5 * hs * k1, inputs(pm), params)
        k3 = f(ts + 0.5 * hs, X + 0.5 * hs * k2, inputs(pm), params)
        k4 = f(ts + hs, X + hs * k3, inputs(pb), params)
        return X + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    for k in range(n_int):
        hk, tk, pk, sk = h[k, m], t0[k, m], p_start[k, m], p_slope[k, m]
        for j in range(n_sub):
            ts, pa = tk + j * hk, pk + sk * (j * hk)
            # the spring law has a kink at P*: a step that crosses it is split there, so
            # that Runge-Kutta keeps its order (the kink costs it two orders otherwise)
            cross = (pa - p_star) * (pa + sk * hk - p_star) < 0.0
            if cross.any():
                tau = np.where(cross, (p_star - pa) / np.where(cross, sk, 1.0), hk)
                X = rk4(X, ts, tau, pa, sk)
                X = rk4(X, ts + tau, hk - tau, pa + sk * tau, sk)
            else:
                X = rk4(X, ts, hk, pa, sk)
        out[k + 1] = X[0]
    members = [np.flatnonzero(m == i) for i in range(len(records))]
    return Replay([out[:n, idx] for n, idx in zip(lengths, members, strict=True)], members)
