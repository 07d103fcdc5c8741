r"""The two-range spring law's breakpoint P*: intervals profiled over it.

For a fixed breakpoint P* the static model is linear in
theta = (F0, F1, Km0, Km1, dK = Kn1 - Km1) (see :mod:`pmctl.identify.static`),
so its weighted residual sum of squares rss(P*) and theta's covariance at that
P* follow from one small linear solve. Held pressures come in levels, and
rss(P*) has a local minimum in each gap between two levels that a spring line
could end in: where the data show the kink weakly, two gaps fit almost equally
well, and the Gauss-Newton covariance at the best one, which sees only that
minimum's curvature, is far too small (its lines can lie 10 standard errors
from the truth, with nothing said).

:func:`breakpoint_intervals` gives profile-likelihood intervals instead: a
coefficient c is inside when some P* and the other coefficients fit with

.. math::

    rss(P^*, c) \le rss_{min} + s^2\, t^2_{0.975,\,n-p},

the likelihood-ratio interval that equals value +/- t stderr for a linear
model. At a fixed P*, holding a coefficient g theta at c raises the residual by
(c - g theta)^2 / (g (A^T W A)^-1 g^T), so each P* of a grid adds an interval
g theta +/- sqrt(g (A^T W A)^-1 g^T (threshold - rss(P*))) and the union over
the grid is the profile interval; P*'s own is the grid's points under the
threshold. Where rss(P*) is one narrow parabola these are the Gauss-Newton
intervals; where it has two minima, both are inside.
"""

from __future__ import annotations

import numpy as np
from scipy import stats


def _conditional(P, x, F, sw, grid, chunk=4_000_000):
    """rss, theta and the inverse of A^T W A (without s^2) at each P* of ``grid``.

    Vectorised: the four columns that do not depend on P* are shared; the hinge
    column -x max(P - P*, 0) is built for a block of grid points at a time.
    """
    fixed = np.column_stack([np.ones_like(P), P, -x, -x * P]) * sw[:, None]
    Fw = F * sw
    Gff, bf = fixed.T @ fixed, fixed.T @ Fw
    m = grid.size
    rss = np.empty(m)
    theta, inverse = np.empty((m, 5)), np.empty((m, 5, 5))
    step = max(1, chunk // max(P.size, 1))
    for start in range(0, m, step):
        g = grid[start:start + step]
        hinge = -(x * sw)[:, None] * np.maximum(P[:, None] - g[None, :], 0.0)   # n x k
        k = g.size
        gram = np.empty((k, 5, 5))
        gram[:, :4, :4] = Gff
        gram[:, :4, 4] = gram[:, 4, :4] = (fixed.T @ hinge).T
        gram[:, 4, 4] = np.einsum("ij,ij->j", hinge, hinge)
        rhs = np.empty((k, 5))
        rhs[:, :4] = bf
        rhs[:, 4] = hinge.T @ Fw
        # scaled to unit diagonal, whatever the units, before solving
        d = np.sqrt(np.maximum(np.einsum("kii->ki", gram), 1e-300))
        scaled = gram / (d[:, :, None] * d[:, None, :])
        # a breakpoint at (or within the spread of) the lowest level leaves A^T W A
        # singular: the line below it is not determined, its variances infinite
        eig = np.linalg.eigvalsh(scaled)
        singular = eig[:, 0] <= 1e-12 * eig[:, -1]
        scaled[singular] = np.eye(5)
        inv = np.linalg.inv(scaled) / (d[:, :, None] * d[:, None, :])
        th = np.einsum("kij,kj->ki", inv, rhs)
        inv[singular] = np.inf
        sl = slice(start, start + k)
        theta[sl], inverse[sl] = th, inv
        # the residual itself, not F^T F - theta^T b: that difference cancels to noise
        res = Fw[:, None] - fixed @ th[:, :4].T - hinge * th[:, 4]
        rss[sl] = np.where(singular, np.inf, np.einsum("ij,ij->j", res, res))
    return rss, theta, inverse


def breakpoint_intervals(P, x, F, sw, reported, s2, dof, span, sd_hat):
    """Profile-likelihood 95 % intervals of (F0, F1, Km0, Km1, Kn0, Kn1, P*).

    Parameters
    ----------
    P, x, F : numpy.ndarray
        Pressure [Pa], contraction [m] and force [N] of the points.
    sw : numpy.ndarray
        Row weights (1 / each point's noise [1/N]).
    reported : numpy.ndarray
        The best fit: F0 [N], F1 [N/Pa], Km0 [N/m], Km1 [N/(m Pa)], Kn0 [N/m],
        Kn1 [N/(m Pa)], P* [Pa].
    s2 : float
        Residual variance of the weighted residual at the best fit (RSS / dof).
    dof : int
        Degrees of freedom of the residual.
    span : tuple of float
        The breakpoints considered [Pa] (see
        :func:`~pmctl.identify.static.breakpoint_span`).
    sd_hat : float
        P*'s Gauss-Newton standard error [Pa], for a fine grid about the best P*.

    Returns
    -------
    dict or None
        ``{name: (low, high)}`` in SI units; None when no breakpoint of the
        grid fits as well as the best one within the threshold (noise-free
        points: the Gauss-Newton intervals are exact enough).
    """
    low, high = span
    p_hat = float(reported[-1])
    grid = np.linspace(low, high, 1201)
    if np.isfinite(sd_hat) and sd_hat > 0.0:
        grid = np.union1d(grid, np.clip(np.linspace(p_hat - 10 * sd_hat, p_hat + 10 * sd_hat,
                                                    401), low, high))
    grid = np.union1d(grid, [min(max(p_hat, low), high)])
    rss, theta, inverse = _conditional(P, x, F, sw, grid)
    threshold = min(rss.min(), s2 * dof) + s2 * stats.t.ppf(0.975, max(dof, 1)) ** 2
    keep = rss <= threshold
    if not keep.any():              # noise-free points: no grid point as close as the best
        return None
    grid, rss, theta, inverse = grid[keep], rss[keep], theta[keep], inverse[keep]
    # each P*'s coefficients, exactly: Kn0 = Km0 - dK P*, Kn1 = Km1 + dK; at a fixed P*
    # the residual rises by (c - value)^2 / (g A^T W A^-1 g^T) when a coefficient is held at c
    F0, F1, Km0, Km1, dK = theta.T
    values = np.column_stack([F0, F1, Km0, Km1, Km0 - dK * grid, Km1 + dK])
    G = np.zeros((grid.size, 6, 5))
    G[:, [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    G[:, 4, 2], G[:, 4, 4] = 1.0, -grid
    G[:, 5, 3] = G[:, 5, 4] = 1.0
    with np.errstate(invalid="ignore"):
        variance = np.einsum("kij,kjl,kil->ki", G, inverse, G)
    variance = np.where(np.isnan(variance), np.inf, variance)
    half = np.sqrt(np.maximum(variance, 0.0) * (threshold - rss)[:, None])
    names = ("F0", "F1", "Km0", "Km1", "Kn0", "Kn1")
    bounds = {n: (float(np.min(values[:, i] - half[:, i])),
                  float(np.max(values[:, i] + half[:, i]))) for i, n in enumerate(names)}
    bounds["P_star"] = (float(grid.min()), float(grid.max()))
    # widen to hold the best fit itself (its P* may lie between grid points)
    for n, v in zip((*names, "P_star"), reported, strict=True):
        lo, hi = bounds[n]
        bounds[n] = (min(lo, float(v)), max(hi, float(v)))
    return bounds

