"""The numerical core of the dynamic fit: start values, the solver, the covariance.

* :func:`equation_error_start`: the force balance of eq. 12 is linear in every
  coefficient once velocity and acceleration are known, so a least-squares fit
  of it on Savitzky-Golay derivatives of the measured contraction gives start
  values close to the answer (the output-error fit then needs a few steps).
* :func:`solve`: the output-error least squares, each record's residual divided
  by its position noise, with the static test's points (divided by their force
  noise) when static coefficients are refitted; the finite-difference Jacobian
  is simulated together with the current point.
* :func:`covariance`: s^2 (J^T J)^-1, plus what two non-white parts of the
  residual add: pressure-sensor noise replayed into the model (propagated
  exactly through the filtered noise's cosine modes, :func:`noise_modes`) and
  the uncertainty of coefficients held at the static fit's values (propagated
  from its covariance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.fft import idct
from scipy.optimize import least_squares
from scipy.signal import savgol_coeffs, savgol_filter

from ..coefficients import COEFFICIENT_KEYS, spring_breakpoint
from ..model import damping_coefficients, net_muscle_force
from .replay import replay

#: Relative perturbation of a (scaled) parameter for the finite-difference Jacobian.
STEP = 1e-6


@dataclass(frozen=True)
class Problem:
    """What a dynamic fit holds fixed: records, masses, coefficients, rules, weights.

    ``sigma_x`` is each record's position noise [m]; ``static`` the static test's
    points ``{"P", "x", "F", "sigma"}`` when they take part in the fit, else None.
    """

    records: list
    masses: np.ndarray
    g: float
    base: dict
    free: tuple
    damping: str
    v_blend: float
    max_step: float
    ties: dict
    sigma_x: np.ndarray
    static: dict | None = None

    def coefficients(self, values, keys=None):
        """The base set with ``keys`` (default the free ones) set to ``values``."""
        c = dict(self.base)
        for key, value in zip(self.free if keys is None else keys, values, strict=True):
            for tied in self.ties.get(key, (key,)):
                c[tied] = value
        return c

    def simulate(self, sets, x0, v0, records=None, masses=None):
        """Contraction of members with coefficient sets ``sets``, spread evenly over records."""
        records = self.records if records is None else records
        masses = self.masses if masses is None else np.asarray(masses, float)
        record_of_member = np.repeat(np.arange(len(records)), len(sets) // len(records))
        params = {f"plant.{k}": np.array([c[k] for c in sets]) for k in COEFFICIENT_KEYS}
        params.update({"plant.M": masses[record_of_member], "plant.g": self.g,
                       "plant.v_blend": self.v_blend, "plant.p_rate_blend": 1e4})
        return replay(records, record_of_member, params, x0, v0, damping=self.damping,
                      max_step=self.max_step).x

    def static_residual(self, sets):
        """Weighted static residuals (model - measured) / sigma_F, one column per set."""
        s = self.static
        stacked = {k: np.array([c[k] for c in sets]) for k in COEFFICIENT_KEYS}
        force = net_muscle_force(s["P"][:, None], s["x"][:, None], 0.0, stacked)
        return (force - s["F"][:, None]) / np.reshape(s["sigma"], (-1, 1))


def finite(x):
    """A trial point that blows the model up is a large residual, not a crash."""
    return np.where(np.isfinite(x), x, 1.0)


def _smoothing_window(t, window):
    dt = float(np.mean(np.diff(t)))
    return max(5, 2 * (int(window / dt) // 2) + 1), dt


def position_noise_level(x, t, window=0.05):
    """Standard deviation [m] of white position noise, from what a cubic smoother removes.

    Over ``window`` seconds a slow record's contraction is a cubic; the
    Savitzky-Golay residual then holds the fraction 1 - h0 of white noise's
    variance, h0 being the smoother's centre weight.
    """
    n, _ = _smoothing_window(t, window)
    if x.size <= 2 * n:
        return float(np.std(np.diff(x)) / math.sqrt(2.0))
    removed = (x - savgol_filter(x, n, 3))[n:-n]
    h0 = float(savgol_coeffs(n, 3)[n // 2])
    return float(np.sqrt(np.mean(removed**2) / (1.0 - h0)))


def _columns(P, x, v, rate, base, rule, v_blend):
    """Force of each coefficient per unit value: F = sum_k c_k column_k (eq. 12-16)."""
    low = P < spring_breakpoint(base)
    w, _ = damping_coefficients(v, {"B0i": 1.0, "B1i": 0.0, "B0d": 0.0, "B1d": 0.0}, rule,
                                v_blend, p_rate=rate)
    return {"F0": np.ones_like(P), "F1": P, "Km0": -x * low, "Km1": -x * P * low,
            "Kn0": -x * ~low, "Kn1": -x * P * ~low, "B0i": -w * v, "B1i": -w * P * v,
            "B0d": -(1.0 - w) * v, "B1d": -(1.0 - w) * P * v}


def equation_error_start(problem, window=0.05):
    """Start values of the free coefficients from the force balance on smoothed derivatives.

    M (x'' + g) = sum_k c_k column_k(P, x, x') is fitted by linear least squares
    over the free c_k, with x' and x'' from a cubic Savitzky-Golay filter over
    ``window`` seconds; the ends of each record, where the filter is one-sided,
    are left out.
    """
    tied = {t for group in problem.ties.values() for t in group[1:]}
    rows, target = [], []
    for rec, M in zip(problem.records, problem.masses, strict=True):
        n, dt = _smoothing_window(rec["t"], window)
        if rec["t"].size <= 2 * n:
            continue
        x, v, a = (savgol_filter(rec["x_measured"], n, 3, deriv=d, delta=dt) for d in (0, 1, 2))
        inner = slice(n, -n)
        cols = _columns(rec["P"][inner], x[inner], v[inner],
                        np.gradient(rec["P"], rec["t"])[inner], problem.base, problem.damping,
                        problem.v_blend)
        for key, group in problem.ties.items():
            cols[key] = sum(cols[k] for k in group)
        fixed = sum(problem.base[k] * cols[k] for k in COEFFICIENT_KEYS
                    if k not in problem.free and k not in tied)
        rows.append(np.column_stack([cols[k] for k in problem.free]))
        target.append(M * (a[inner] + problem.g) - fixed)
    if not rows:
        return np.array([problem.base[k] for k in problem.free])
    A, y = np.vstack(rows), np.concatenate(target)
    norm = np.linalg.norm(A, axis=0)
    theta = np.linalg.lstsq(A / np.where(norm > 0, norm, 1.0), y, rcond=None)[0]
    theta = theta / np.where(norm > 0, norm, 1.0)
    return np.where(norm > 0, theta, [problem.base[k] for k in problem.free])


@dataclass(frozen=True)
class Solution:
    """Output-error optimum: parameters (free coefficients, then x0, v0 of each record)."""

    values: np.ndarray
    jacobian: np.ndarray          # d(weighted residual) / d(parameter), SI units
    residual: np.ndarray          # weighted: dynamic (model - measured) / sigma_x, then static
    runs: int

    def dynamic_residual(self, problem):
        """Unweighted dynamic residual of each record [m]."""
        out, offset = [], 0
        for rec, sigma in zip(problem.records, problem.sigma_x, strict=True):
            n = rec["t"].size
            out.append(self.residual[offset:offset + n] * sigma)
            offset += n
        return out


def _members(problem, q, scales, s_x, moves):
    """Coefficient sets and initial states of one member per record and move.

    ``moves`` lists (parameter index or None, step); the parameters are the free
    coefficients (scaled by ``scales``) and then x0, v0 of each record (by ``s_x``).
    """
    n_free = len(problem.free)
    sets, x0, v0 = [], [], []
    for r in range(len(problem.records)):
        for index, step in moves(r):
            qj = q.copy()
            if index is not None:
                qj[index] += step
            sets.append(problem.coefficients(qj[:n_free] * scales))
            x0.append(qj[n_free + 2 * r] * s_x[r])
            v0.append(qj[n_free + 2 * r + 1] * s_x[r])
    return sets, x0, v0


def solve(problem, values, scales, bounds):
    """Least squares over scaled (coefficients, x0_r, v0_r); see :class:`Solution`."""
    n_free, n_rec = len(problem.free), len(problem.records)
    x_meas = [r["x_measured"] for r in problem.records]
    n_dyn = sum(x.size for x in x_meas)
    n_static = 0 if problem.static is None else problem.static["F"].size
    if n_dyn + n_static <= n_free + 2 * n_rec:
        raise ValueError(f"{n_dyn} samples for {n_free + 2 * n_rec} parameters (coefficients "
                         "and each record's initial state); record more")
    s_x = np.array([max(float(np.ptp(x)), 1e-4) for x in x_meas])
    scale = np.concatenate([scales, np.repeat(s_x, 2)])
    x_first = np.array([x[0] for x in x_meas])
    q0 = np.concatenate([values / scales, np.ravel(np.column_stack([x_first / s_x,
                                                                    np.zeros(n_rec)]))])
    lower, upper = np.full(q0.size, -np.inf), np.full(q0.size, np.inf)
    for i, key in enumerate(problem.free):
        if bounds and key in bounds:
            lower[i], upper[i] = (float(b) / scales[i] for b in bounds[key])
    cache, runs = {}, [0]

    def evaluate(q):
        key = q.tobytes()
        if key in cache:
            return cache[key]
        steps = STEP * np.maximum(np.abs(q), 1.0)
        own = [(n_free + 2 * r, n_free + 2 * r + 1) for r in range(n_rec)]

        def moves(r):             # the point, each coefficient, then this record's x0 and v0
            return [(None, 0.0)] + [(i, steps[i]) for i in (*range(n_free), *own[r])]

        sets, x0, v0 = _members(problem, q, scales, s_x, moves)
        xs = problem.simulate(sets, x0, v0)
        runs[0] += 1
        J = np.zeros((n_dyn + n_static, q.size))
        residual, offset = [], 0
        for r, (x, xm) in enumerate(zip(xs, x_meas, strict=True)):
            base = finite(x[:, 0])
            residual.append((base - xm) / problem.sigma_x[r])
            block = slice(offset, offset + xm.size)
            for j, index in enumerate((*range(n_free), *own[r])):
                J[block, index] = (finite(x[:, 1 + j]) - base) / steps[index] \
                    / problem.sigma_x[r]
            offset += xm.size
        if n_static:
            static = problem.static_residual(sets[:1 + n_free])     # record 0's members
            residual.append(static[:, 0])
            J[n_dyn:, :n_free] = (static[:, 1:] - static[:, :1]) / steps[:n_free]
        cache.clear()
        cache[key] = (np.concatenate(residual), J)
        return cache[key]

    best = least_squares(lambda q: evaluate(q)[0], np.clip(q0, lower, upper),
                         jac=lambda q: evaluate(q)[1], bounds=(lower, upper), method="trf",
                         x_scale=1.0, xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=100)
    residual, J = evaluate(best.x)
    return Solution(best.x * scale, J / scale, residual, runs[0])


def fixed_sensitivity(problem, solution, keys):
    """d(weighted residual) / d(coefficient) for coefficients held fixed, at the solution."""
    n_free = len(problem.free)
    values = np.array([problem.base[k] for k in keys])
    steps = STEP * np.maximum(np.abs(values), 1e-300)
    sets, x0, v0 = [], [], []
    for r in range(len(problem.records)):
        for j in range(len(keys) + 1):
            moved = values.copy()
            if j:
                moved[j - 1] += steps[j - 1]
            c = problem.coefficients(solution.values[:n_free])
            c.update(_with_ties(problem, keys, moved))
            sets.append(c)
            x0.append(solution.values[n_free + 2 * r])
            v0.append(solution.values[n_free + 2 * r + 1])
    xs = problem.simulate(sets, x0, v0)
    blocks = [(x[:, 1:] - x[:, :1]) / steps / sigma for x, sigma in zip(xs, problem.sigma_x,
                                                                        strict=True)]
    if problem.static is not None:
        static = problem.static_residual(sets[:len(keys) + 1])
        blocks.append((static[:, 1:] - static[:, :1]) / steps)
    return np.vstack(blocks)


def _with_ties(problem, keys, values):
    out = {}
    for key, value in zip(keys, values, strict=True):
        for tied in problem.ties.get(key, (key,)):
            out[tied] = value
    return out


def pressure_noise_level(raw, filtered, dt):
    """Standard deviation [Pa] of the white pressure noise in what the filter removed.

    White noise has a flat spectrum, so its level is read off the upper half of
    the band, far from any excitation: E|X_k|^2 = n sigma^2 for the discrete
    Fourier transform X of n samples.
    """
    removed = raw - filtered
    power = np.abs(np.fft.rfft(removed)) ** 2
    f = np.fft.rfftfreq(removed.size, dt)
    return math.sqrt(float(np.mean(power[f > 0.25 / dt])) / removed.size)


#: The filter's cosine modes kept in the pressure-noise covariance: those below this multiple
#: of its cutoff. Above it, the order-8 Butterworth filter run forward and backward passes
#: under 1.6e-5 of a mode (|H|^2 = 1 / (1 + 2^16) at twice the cutoff).
MODE_LIMIT = 2.0

#: Members of one stacked replay when propagating pressure noise (bounds its memory).
_CHUNK = 256


def mode_count(t, cutoff):
    """Cosine modes of a record below :data:`MODE_LIMIT` times the filter's ``cutoff`` [Hz]."""
    duration = (t.size - 1) * float(np.mean(np.diff(t)))
    return min(t.size, math.floor(2.0 * duration * MODE_LIMIT * cutoff) + 1)


def noise_modes(t, cutoff, smooth, modes=None):
    """Filtered cosine modes whose outer products sum to the filtered white noise's covariance.

    White noise of unit variance on a record's N samples has covariance I = C^T C
    for any orthonormal basis C; through the fit's linear filter F its covariance
    is therefore exactly F F^T = sum_k (F c_k)(F c_k)^T. The basis here is the
    orthonormal DCT-I (rows c_k: k half-periods of a cosine over the record,
    symmetric about the first and the last sample, as the filter's even
    extension is), in which F is nearly diagonal: it removes the modes above its
    cutoff, so the sum is kept for the frequencies k / (2 (N - 1) dt) up to
    :data:`MODE_LIMIT` times the cutoff (:func:`mode_count`: about 4 T f_c + 1
    modes for a record of T seconds). What is left out is the filter's start-up
    transient at the record's ends: about 2e-3 of the noise variance of the first
    and last samples, 3e-4 of the whole covariance.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times [s] (uniform).
    cutoff : float
        The filter's cutoff [Hz].
    smooth : callable
        ``smooth(values, t)``: the filter, along the last axis.
    modes : range, optional
        Which modes k; default all that are kept.

    Returns
    -------
    numpy.ndarray
        Rows F c_k [unit noise], shape (len(modes), N).
    """
    modes = range(mode_count(t, cutoff)) if modes is None else modes
    basis = np.zeros((len(modes), t.size))
    basis[np.arange(len(modes)), np.asarray(modes, int)] = 1.0
    return smooth(idct(basis, type=1, norm="ortho", axis=-1), t)


def pressure_response(problem, solution, r, perturbations):
    """Weighted change of record ``r``'s residual when its pressure moves by each row.

    The fitted model replays the record's (filtered) pressure plus each row of
    ``perturbations`` [Pa] (shape (m, N)); returns (model - fitted) / sigma_x,
    shape (N, m).
    """
    n_free = len(problem.free)
    rec = problem.records[r]
    c = problem.coefficients(solution.values[:n_free])
    x0, v0 = solution.values[n_free + 2 * r], solution.values[n_free + 2 * r + 1]
    records = [{"t": rec["t"], "P": rec["P"]}] + [
        {"t": rec["t"], "P": np.clip(rec["P"] + row, 0.0, None)} for row in perturbations]
    m = len(records)
    xs = problem.simulate([c] * m, [x0] * m, [v0] * m, records=records,
                          masses=[problem.masses[r]] * m)
    return np.array([(x[:, 0] - xs[0][:, 0]) / problem.sigma_x[r] for x in xs[1:]]).T


def _pressure_noise_part(problem, solution, inverse, noise, smooth, cutoff, realisations,
                         seed):
    """What the pressure noise adds: its covariance of the parameters, its unabsorbed RSS.

    Record r's filtered noise has covariance sigma_r^2 F F^T. With ``realisations``
    None, that is the exact sum over :func:`noise_modes`; otherwise it is estimated
    from that many filtered draws (seeded by ``seed``). The modes are replayed at
    about the amplitude of the filtered noise itself, the size the fit sees, and
    scaled back. The estimates move by d = (J^T J)^-1 J^T dr; the residual keeps
    |dr|^2 - dr^T J d of the change dr, which is therefore not white noise.
    Replays are stacked :data:`_CHUNK` at a time, which bounds the memory.
    ``inverse`` is (J^T J)^-1, 0 for a parameter the data do not depend on.
    """
    J = solution.jacobian
    extra = np.zeros_like(inverse)
    unabsorbed, offset = 0.0, 0
    rng = np.random.default_rng(seed)
    for r, rec in enumerate(problem.records):
        n, t = rec["t"].size, rec["t"]
        total = 0 if noise[r] <= 0 else (mode_count(t, cutoff) if realisations is None
                                         else realisations)
        size = noise[r] * math.sqrt(max(total, 1))
        for first in range(0, total, _CHUNK):
            rows = range(first, min(first + _CHUNK, total))
            if realisations is None:
                perturbations = size * noise_modes(t, cutoff, smooth, rows)
                scale, weight = noise[r] / size, 1.0
            else:
                perturbations = smooth(rng.normal(0.0, noise[r], (len(rows), n)), t)
                scale, weight = 1.0, 1.0 / realisations
            dr = scale * pressure_response(problem, solution, r, perturbations)
            g = J[offset:offset + n].T @ dr                      # J^T dr
            d_theta = inverse @ g
            extra += weight * (d_theta @ d_theta.T)
            unabsorbed += weight * float(np.sum(dr**2) - np.sum(g * d_theta))
        offset += n
    return extra, unabsorbed


def covariance(problem, solution, *, noise, smooth, cutoff, realisations, seed, fixed=None):
    """Covariance of all parameters of ``solution`` (coefficients, then initial states).

    ``noise`` is each record's pressure-noise standard deviation [Pa] (0: none),
    ``smooth(values, t)`` the fit's pressure filter (along the last axis) and
    ``cutoff`` its cutoff [Hz]; ``realisations`` None propagates the filtered noise's
    exact covariance, an integer estimates it from that many draws seeded by
    ``seed`` (see :func:`_pressure_noise_part`); ``fixed`` = (keys, C) gives
    coefficients held fixed with their covariance C.
    """
    J = solution.jacobian
    norm = np.linalg.norm(J, axis=0)
    seen = norm > 0.0
    Js = J[:, seen] / norm[seen]
    inverse = np.zeros((J.shape[1], J.shape[1]))
    inverse[np.ix_(seen, seen)] = np.linalg.inv(Js.T @ Js) / np.outer(norm[seen], norm[seen])
    inverse[~seen, ~seen] = np.inf
    finite = np.where(np.isfinite(inverse), inverse, 0.0)     # no information: no move
    pseudo = finite @ J.T                                           # (J^T J)^-1 J^T
    dof = max(J.shape[0] - J.shape[1], 1)
    rss = float(solution.residual @ solution.residual)
    extra = np.zeros_like(inverse)
    explained = 0.0
    # each part adds to the estimates' covariance what it moves them by, and to the residual
    # what the fit cannot absorb; the latter is not white noise, so it leaves s^2
    if any(noise):
        extra, explained = _pressure_noise_part(problem, solution, finite, noise, smooth,
                                                cutoff, realisations, seed)
    if fixed is not None and len(fixed[0]):
        S = fixed_sensitivity(problem, solution, fixed[0])
        lam, V = np.linalg.eigh(fixed[1])
        E = S @ (V * np.sqrt(np.clip(lam, 0.0, None)))            # S C^(1/2)
        extra += (pseudo @ E) @ (pseudo @ E).T
        explained += float(np.sum((E - J @ (pseudo @ E)) ** 2))
    s2 = max(rss - explained, 0.0) / dof
    return s2 * inverse + extra, dof
