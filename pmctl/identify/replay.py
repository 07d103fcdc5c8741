"""Replaying measured pressure into the muscle model: many parameter sets at once.

The dynamic fit simulates the equation of pmctl's :func:`~pmctl.muscle_plant`
block (eq. 12 with d = 0, its force from :mod:`pmctl.model.laws`: the pressure
terms once per step, :func:`~pmctl.model.laws.pressure_terms`, and the motion's
part at each stage, :func:`~pmctl.model.laws.net_force_of_terms`) driven by a
record's pressure, for the current coefficients and for each of their
perturbations (the columns of a finite-difference Jacobian), and for several
records. All of them are *members* of one stacked state, integrated together
by the classical fourth-order Runge-Kutta method on each record's own sample
grid: each sample interval split into equal steps no longer than ``max_step``,
the pressure linear in between, so that every stage sees the input exactly and
its kinks fall on step boundaries; or, for uniform samples much closer than
``max_step`` (a 1 kHz record and 2 ms steps), an even number of samples per
step, the stages at actual samples and the samples in between from the cubic
Hermite interpolant through the step's ends. A step in which the pressure
crosses the spring law's breakpoint P* is split at the crossing, where the law
has a kink. Every function works on arrays of members, as in :mod:`pmctl.sim.batch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.coefficients import spring_breakpoint
from ..model.laws import inflation_weight, net_force_of_terms, pressure_terms

__all__ = ["Replay", "replay"]


def _stepping(records, max_step):
    """(stride, n_sub): samples per step when uniform samples are short, else steps per sample.

    Records sampled uniformly at one interval much shorter than ``max_step`` are
    stepped over ``stride`` (even) samples at a time; otherwise every sample
    interval is split into ``n_sub`` equal steps no longer than ``max_step``.
    """
    steps = [np.diff(r["t"]) for r in records]
    first = float(steps[0][0])
    uniform = all(math.isclose(d.min(), first, rel_tol=1e-9)
                  and math.isclose(d.max(), first, rel_tol=1e-9) for d in steps)
    stride = 2 * int(max_step / first / 2 + 1e-9) if uniform else 0
    if stride >= 2:
        return stride, 1
    return 1, max(1, math.ceil(max(float(d.max()) for d in steps) / max_step - 1e-9))


def _steps(t, P, stride, n_sub):
    """Runge-Kutta steps over one record: start, length and the pressure at the three stages."""
    if stride > 1:
        pad = -(t.size - 1) % stride              # hold the last pressure to a whole step
        dt = t[1] - t[0]
        t = np.concatenate([t, t[-1] + dt * np.arange(1, pad + 1)])
        P = np.concatenate([P, np.full(pad, P[-1])])
        a = np.arange(0, t.size - 1, stride)
        return {"t": t[a], "h": t[a + stride] - t[a], "pa": P[a], "pm": P[a + stride // 2],
                "pb": P[a + stride]}
    dt = np.diff(t)
    frac = np.arange(n_sub) / n_sub
    h = np.repeat(dt / n_sub, n_sub)
    slope = np.repeat(np.diff(P) / dt, n_sub)
    pa = (P[:-1, None] + np.diff(P)[:, None] * frac).ravel()
    return {"t": (t[:-1, None] + dt[:, None] * frac).ravel(), "h": h, "pa": pa,
            "pm": pa + 0.5 * slope * h, "pb": pa + slope * h}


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


#: A Runge-Kutta step over which the velocity rule's blend weight moves by more than this is
#: redone in equal parts, as many as make each part's move about this (the blend is smooth,
#: but turns within a fraction of a millisecond when the mass reverses fast).
BLEND_LIMIT = 0.02

#: Most parts a step is redone in across the damping blend: its error falls by up to 8^4.
BLEND_PARTS = 8


def _refined(X, X_old, blend, hk, cross, parts_of):
    """``X`` with the members whose damping blend moved over the step redone in parts.

    ``parts_of(which)`` gives the members ``which``'s part step ``step(Y, h, s0, s1)``,
    from ``Y`` over the part s0-s1 (fractions of the step) of length ``h``. Members whose
    step was split at P* are left as they are (both are rare).
    """
    w_old, w_new = np.tanh(X_old[1] / blend), np.tanh(X[1] / blend)
    moved = 0.5 * np.abs(w_new - w_old) / BLEND_LIMIT
    which = np.flatnonzero((moved > 1.0) & ~cross)
    if which.size == 0:
        return X
    parts = min(BLEND_PARTS, math.ceil(float(moved[which].max())) + 1)
    step = parts_of(which)
    Y = X_old[:, which]
    h = hk[which] / parts
    for j in range(parts):
        Y = step(Y, h, j / parts, (j + 1) / parts)
    X = X.copy()
    X[:, which] = Y
    return X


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
        Inflation/deflation rule of the plant (see :mod:`pmctl.model.laws`).
    max_step : float, default 1e-3
        Longest Runge-Kutta step [s]; a longer sample interval is split, shorter
        uniform ones are stepped over in pairs (or fours, ...).

    Returns
    -------
    Replay
        Contraction of each member at its record's sample times.
    """
    p = {key.split(".", 1)[1]: value for key, value in params.items()
         if key.startswith("plant.")}
    m = np.asarray(record_of_member)
    n_members = m.size
    lengths = [r["t"].size for r in records]
    stride, n_sub = _stepping(records, max_step)
    plan = [_steps(r["t"], r["P"], stride, n_sub) for r in records]
    n_steps = max(q["h"].size for q in plan)
    # per step and record, padded with zero-length steps: start, length, stage pressures
    grid = {key: np.zeros((n_steps, len(records))) for key in ("t", "h", "pa", "pm", "pb")}
    for i, q in enumerate(plan):
        k = q["h"].size
        for key, values in grid.items():
            values[:k, i] = q[key]
        for key in ("pa", "pm", "pb"):
            grid[key][k:, i] = records[i]["P"][-1]
    X = np.array([np.asarray(x0, float), np.asarray(v0, float)])
    out = np.zeros((max(lengths), n_members))
    out[0] = X[0]
    p_star = np.broadcast_to(spring_breakpoint(p), (n_members,))

    def rk4(X, hs, pa, pm, pb, p=p, terms=None):
        """One classical Runge-Kutta step of the plant (eq. 12, d = 0) for the members of p.

        ``terms``: the pressure terms at the three stages, when computed already.
        """
        ta, tm, tb = terms if terms is not None else (pressure_terms(q, p) for q in (pa, pm, pb))
        rate = 0.0 if pa is None else (pb - pa) / np.where(hs > 0.0, hs, 1.0)
        weight = p["M"] * p["g"]

        def f(X, terms):
            x, v = X
            w = inflation_weight(v, damping, p["v_blend"], p_rate=rate,
                                 p_rate_blend=p.get("p_rate_blend", 1e4))
            return np.array([v, (net_force_of_terms(terms, x, v, w) - weight) / p["M"]])
        k1 = f(X, ta)
        k2 = f(X + 0.5 * hs * k1, tm)
        k3 = f(X + 0.5 * hs * k2, tm)
        k4 = f(X + hs * k3, tb)
        return X + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    motion = {k: p[k] for k in ("M", "g", "v_blend")}

    def parts_of(which, ends):
        """The part steps of the members ``which`` (velocity rule, no P* crossed).

        Within one spring branch the pressure terms are linear in P, and P is linear
        over the step: the parts' stage terms interpolate the step's end terms ``ends``.
        """
        start = np.array(ends[0])[:, which]
        change = np.array(ends[1])[:, which] - start
        picked = {k: (v[which] if np.ndim(v) else v) for k, v in motion.items()}

        def step(Y, h, s0, s1):
            return rk4(Y, h, None, None, None, p=picked,
                       terms=(start + s0 * change, start + (0.5 * (s0 + s1)) * change,
                              start + s1 * change))
        return step

    # the pressure terms at every step's stages, in blocks of steps: computed once per step
    # and member, not at each of the four Runge-Kutta stages
    block = max(1, 2_000_000 // max(n_members, 1))
    stage_terms = {}

    def terms_at(k):
        first = k - k % block
        if first not in stage_terms:
            stage_terms.clear()
            rows = slice(first, min(first + block, n_steps))
            stage_terms[first] = [pressure_terms(grid[key][rows][:, m], p)
                                  for key in ("pa", "pm", "pb")]
        i = k - first
        return tuple(tuple(term[i] for term in stage) for stage in stage_terms[first])

    # the velocity rule's blend w = (1 + tanh(v / v_blend)) / 2 turns within a fraction of a
    # millisecond when the mass reverses fast: a step over which w moves is redone in parts
    blend = (np.broadcast_to(np.asarray(p["v_blend"], float), (n_members,))
             if damping == "velocity" and stride == 1 else None)

    last = 0
    for k in range(n_steps):
        hk = grid["h"][k, m]
        pa, pm, pb = grid["pa"][k, m], grid["pm"][k, m], grid["pb"][k, m]
        # the spring law has a kink at P*: a step that crosses it is split there, so that
        # Runge-Kutta keeps its order (the kink costs it two orders otherwise)
        cross = (pa - p_star) * (pb - p_star) < 0.0
        X_old = X
        if cross.any():
            frac = np.where(cross, (p_star - pa) / np.where(cross, pb - pa, 1.0), 1.0)
            p_cut = pa + frac * (pb - pa)
            X = rk4(X, frac * hk, pa, 0.5 * (pa + p_cut), p_cut)
            X = rk4(X, (1.0 - frac) * hk, p_cut, 0.5 * (p_cut + pb), pb)
        else:
            X = rk4(X, hk, pa, pm, pb, terms=terms_at(k))
        if blend is not None:
            ends = terms_at(k)[::2]                 # at the step's start and end
            X = _refined(X, X_old, blend, hk, cross,
                         lambda which, ends=ends: parts_of(which, ends))
        if stride == 1:
            if (k + 1) % n_sub == 0:
                last += 1
                out[last] = X[0]
        else:
            # samples inside the step from the cubic Hermite through x and v at its ends
            # (as accurate as the Runge-Kutta step itself)
            for j in range(1, stride + 1):
                if last + 1 >= out.shape[0]:
                    break
                s = j / stride
                h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
                h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
                last += 1
                out[last] = (h00 * X_old[0] + h10 * hk * X_old[1] + h01 * X[0]
                             + h11 * hk * X[1])
    members = [np.flatnonzero(m == i) for i in range(len(records))]
    return Replay([out[:n, idx] for n, idx in zip(lengths, members, strict=True)], members)
