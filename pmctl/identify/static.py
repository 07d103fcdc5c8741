r"""Static identification: force against contraction at held pressures gives F(P) and K(P).

At rest (v = 0) the model of eq. 12-16 says the muscle pulls with

.. math::

    F = F_0 + F_1 P - K(P)\,x

so force measured at several contractions x and held pressures P (isometric
points, or isotonic ones where F = M g) determine F0, F1 and the spring law:
one line K = K0 + K1 P, or two lines that meet at a breakpoint P* (Table 1's
Km below P*, Kn above), continuous there. For a fixed P* the model is linear in
(F0, F1, Km0, Km1, Kn1) through the hinge h = max(P - P*, 0):

.. math::

    K(P) = K_{m0} + K_{m1} P + (K_{n1} - K_{m1})\,h, \qquad
    K_{n0} = K_{m0} + (K_{m1} - K_{n1}) P^*

so P* is found by minimising the least-squares residual over P* (a profile
search: a grid between the lowest and the highest held level, then Brent's
method), and all six parameters are then polished together by Gauss-Newton.
One line's standard errors and 95 % intervals (Student t) come from its
Jacobian; two lines' are profiled over P* (``pmctl.identify._breakpoint``):
the residual has a minimum in each gap between held levels, and where two gaps
fit about as well, as when the two slopes differ by a few standard errors, the
step from the better one alone would give intervals far too narrow.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from matplotlib.figure import Figure
from scipy import stats
from scipy.optimize import least_squares, minimize_scalar

from ..model.files import CoefficientSet
from ._breakpoint import breakpoint_intervals
from ._stats import (
    Estimates,
    IdentifiabilityWarning,
    estimates,
    warn_correlated,
)
from .data import read_table
from .provenance import fit_record, fits_provenance

__all__ = ["SPRING_LAWS", "StaticFit", "fit_static"]

#: Spring laws :func:`fit_static` can fit.
SPRING_LAWS = ("two-range", "one-range")

#: Damping coefficients a static test cannot see; 0 until :func:`~pmctl.identify.fit_dynamic`.
_NO_DAMPING = {"B0i": 0.0, "B1i": 0.0, "B0d": 0.0, "B1d": 0.0}


@dataclass(frozen=True)
class StaticFit:
    """Outcome of :func:`fit_static`.

    Parameters
    ----------
    coeffs : pmctl.CoefficientSet
        The ten coefficients (SI units) with the pressure range of the points
        used and the provenance; the damping entries are those given to the
        fit (0 by default: a static test cannot see damping).
    estimates : Estimates
        Fitted parameters ``F0, F1, Km0, Km1, Kn0, Kn1`` (and ``P_star`` [Pa]
        for two ranges) with ``stderr``, ``intervals`` (95 %) and ``correlation``;
        two ranges' intervals are profiled over P* (not always symmetric about
        the estimate) and each ``stderr`` is its interval's half width over t.
    residual_rms : float
        RMS of measured minus fitted force [N].
    points : dict
        The points used, ``{"P": Pa, "x": m, "F": N, "residual": N, "sigma": N}``,
        ``sigma`` being each point's estimated force noise.
    spring : str
        ``"two-range"`` or ``"one-range"``.
    dropped : int, default 0
        Points left out as slack (force at most ``min_force``: the muscle not
        taut), among those inside ``P_range``.
    P_offset : float, default 0.0
        The pressure offset subtracted from the recorded pressures [Pa] (the
        sensor's reading at zero gauge pressure).
    """

    coeffs: CoefficientSet
    estimates: Estimates
    residual_rms: float
    points: dict = field(repr=False)
    spring: str = "two-range"
    dropped: int = 0
    P_offset: float = 0.0

    @property
    def stderr(self) -> dict:
        """Standard error of each fitted parameter, in its SI unit."""
        return self.estimates.stderr

    @property
    def intervals(self) -> dict:
        """95 % interval ``(low, high)`` of each fitted parameter, in its SI unit."""
        return self.estimates.intervals

    def plot(self, figure=None):
        """Measured force against contraction per pressure level, the fit, and residuals.

        Parameters
        ----------
        figure : matplotlib.figure.Figure, optional
            Figure to draw into; default a new one.

        Returns
        -------
        matplotlib.figure.Figure
            Left: force [N] against contraction [mm], a colour per held
            pressure, with the fitted line at that level's mean pressure.
            Right: residuals [N] against pressure [kPa].
        """
        fig = figure or Figure(figsize=(9, 4), layout="constrained")
        left, right = fig.subplots(1, 2)
        P, x, F = self.points["P"], self.points["x"], self.points["F"]
        for level in pressure_levels(P):
            mean = P[level].mean()
            line = left.plot(1e3 * x[level], F[level], "o", ms=3,
                             label=f"{mean / 1e3:.0f} kPa")[0]
            xs = np.linspace(x[level].min(), x[level].max(), 2)
            left.plot(1e3 * xs, _force(mean, xs, self.coeffs), color=line.get_color())
        left.set_xlabel("contraction x [mm]")
        left.set_ylabel("force F [N]")
        left.legend(fontsize="small", ncols=2)
        right.plot(P / 1e3, self.points["residual"], ".", ms=3)
        right.axhline(0.0, color="k", lw=0.8)
        right.set_xlabel("pressure P [kPa]")
        right.set_ylabel("measured - fitted force [N]")
        right.set_title(f"residual RMS {self.residual_rms:.3g} N")
        return fig


def _force(P, x, c):
    from ..model.laws import spring_coefficients  # noqa: PLC0415 - keeps the import graph flat

    K0, K1 = spring_coefficients(P, c)
    return c["F0"] + c["F1"] * P - (K0 + K1 * P) * x


def pressure_levels(P, gap=None):
    """Index arrays of the points held at one pressure, from low to high pressure.

    Levels are split where sorted pressures jump by more than ``gap`` [Pa]
    (default 2 % of the largest pressure).
    """
    order = np.argsort(P)
    gap = 0.02 * float(np.max(P)) if gap is None else gap
    cuts = np.flatnonzero(np.diff(P[order]) > gap) + 1
    return np.split(order, cuts)


def _design(P, x, p_star):
    hinge = np.maximum(P - p_star, 0.0)
    return np.column_stack([np.ones_like(P), P, -x, -x * P, -x * hinge])


def _linear_fit(A, F, sw):
    """Weighted least squares (row weights ``sw``^2): coefficients and unweighted residual."""
    Aw = A * sw[:, None]
    scale = np.linalg.norm(Aw, axis=0)
    scale[scale == 0.0] = 1.0
    theta, *_ = np.linalg.lstsq(Aw / scale, F * sw, rcond=None)
    theta = theta / scale
    return theta, F - A @ theta


def breakpoint_span(P):
    """Breakpoints the two-range fit considers [Pa], a tuple (low, high).

    From the highest recorded pressure of the lowest held level to the lowest of the
    highest level: inside an end level's spread of recorded pressures a breakpoint would
    leave the line beyond it a few of that level's points to fit, their noise through a
    slope as steep as it likes.
    """
    levels = pressure_levels(P)
    return float(P[levels[0]].max()), float(P[levels[-1]].min())


def _profile(P, x, F, sw):
    """Breakpoint that minimises the weighted residual, by a grid then Brent's method."""
    low, high = breakpoint_span(P)

    def rss(p_star):
        _, res = _linear_fit(_design(P, x, p_star), F, sw)
        return float((res * sw) @ (res * sw))

    grid = np.linspace(low, high, 201)
    values = [rss(p) for p in grid]
    best = int(np.argmin(values))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    found = minimize_scalar(rss, bounds=(lo, hi), method="bounded",
                            options={"xatol": 1e-10 * (high - low)})
    return float(found.x) if found.fun <= values[best] else float(grid[best])


def _two_range(P, x, F, sw):
    """(F0, F1, Km0, Km1, Kn1, P*), the model's Jacobian and the residual at the optimum."""
    p_star = _profile(P, x, F, sw)
    theta, _ = _linear_fit(_design(P, x, p_star), F, sw)
    F0, F1, Km0, Km1, dK1 = theta
    start = np.array([F0, F1, Km0, Km1, Km1 + dK1, p_star])
    scale = np.maximum(np.abs(start), 1e-12)

    def model(q):
        F0, F1, Km0, Km1, Kn1, p_star = q * scale
        return F0 + F1 * P - x * (Km0 + Km1 * P + (Kn1 - Km1) * np.maximum(P - p_star, 0.0))

    def jac(q):
        *_, Km1, Kn1, p_star = q * scale
        hinge = np.maximum(P - p_star, 0.0)
        J = np.column_stack([np.ones_like(P), P, -x, -x * (P - hinge), -x * hinge,
                             x * (Kn1 - Km1) * (P > p_star)])
        return J * scale

    polished = least_squares(lambda q: (model(q) - F) * sw, start / scale,
                             jac=lambda q: jac(q) * sw[:, None], method="lm",
                             xtol=1e-15, ftol=1e-15, gtol=1e-15)
    low, high = breakpoint_span(P)
    inside = low <= polished.x[-1] * scale[-1] <= high       # P* within the data
    q = polished.x if inside and polished.cost <= 0.5 * np.sum(((model(start / scale) - F)
                                                               * sw) ** 2) else start / scale
    return q * scale, jac(q) / scale, F - model(q)


def _fit(P, x, F, spring, sw):
    """One weighted fit: parameters, model Jacobian, residual, and the Table 1 coefficients."""
    if spring == "two-range":
        q, J, residual = _two_range(P, x, F, sw)
        F0, F1, Km0, Km1, Kn1, p_star = q
        Kn0 = Km0 + (Km1 - Kn1) * p_star
        values = {"F0": F0, "F1": F1, "Km0": Km0, "Km1": Km1, "Kn0": Kn0, "Kn1": Kn1}
        return q, J, residual, values
    A = _design(P, x, 0.0)[:, :4]
    theta, residual = _linear_fit(A, F, sw)
    F0, F1, K0, K1 = theta
    return theta, A, residual, {"F0": F0, "F1": F1, "Km0": K0, "Km1": K1, "Kn0": K0, "Kn1": K1}


def held_pressure_noise(P):
    """Standard deviation [Pa] of recorded pressure about its held levels (pooled)."""
    levels = [P[i] for i in pressure_levels(P) if i.size > 1]
    n = sum(level.size - 1 for level in levels)
    return float(np.sqrt(sum(np.sum((lv - lv.mean()) ** 2) for lv in levels) / n)) if n else 0.0


def _weights(P, x, residual, values, sigma_P, dof):
    """Row weights 1 / sqrt(sigma_F^2 + (H1 sigma_P)^2): force noise plus pressure noise.

    sigma_F^2 [N^2] is the residual's variance over its ``dof`` degrees of freedom (points
    less coefficients: a fit's residual is smaller than the noise) less the pressure part.
    """
    from ..model.laws import spring_coefficients  # noqa: PLC0415

    _, K1 = spring_coefficients(P, values)
    H1 = values["F1"] - K1 * x                     # dF/dP at rest
    part = (H1 * sigma_P) ** 2
    rss = float(residual @ residual)
    sigma_F2 = max(rss / dof - float(np.mean(part)), 1e-6 * rss / residual.size)
    return 1.0 / np.sqrt(sigma_F2 + part)


def fit_static(data, *, spring="two-range", P_range=None, damping=None, pressure_noise="auto",
               columns=None, units=None, min_force=0.0, P_offset=None, sep=None, decimal=None,
               comment=None, encoding=None, skiprows=None):
    """Fit F0, F1 and the spring law to force measured at rest at held pressures.

    Parameters
    ----------
    data : pandas.DataFrame, mapping or str
        Points with columns ``P`` [Pa], ``x`` [m] and ``F`` [N] (force the
        muscle pulls with, at rest); see
        :func:`~pmctl.identify.read_measurements` for ``columns`` and ``units``.
    spring : {"two-range", "one-range"}, default "two-range"
        Two lines meeting at a breakpoint P* the fit finds (continuous at P*),
        or one line (``Km = Kn``).
    P_range : tuple of float, optional
        Use only points with P_range[0] <= P <= P_range[1] [Pa].
    damping : mapping, optional
        ``B0i, B1i, B0d, B1d`` to put into the returned set (default 0).
    pressure_noise : float, "auto" or None, default "auto"
        Standard deviation [Pa] of the recorded pressure about the held one;
        "auto": pooled from the spread within each held level; None: not
        accounted for (ordinary least squares).
    columns, units : mapping, optional
        Column names and units, as for :func:`~pmctl.identify.read_measurements`.
    min_force : float or None, default 0.0
        Points with a force at most this [N] are slack (the muscle not taut,
        so the model does not hold) and left out, counted in ``dropped``, with
        a warning; None keeps every point. A slack muscle's load cell reads 0
        plus its noise, so set it a few times the force noise above 0 to leave
        out the slack points whose noise reads positive.
    P_offset : float or "auto", optional
        The pressure sensor's reading at zero gauge pressure [Pa], subtracted;
        "auto" estimates it from readings near 0 (see
        :func:`~pmctl.identify.data.read_table`). The offset subtracted is
        the result's ``P_offset``.
    sep, decimal, comment, encoding, skiprows : optional
        How a file is read (default: detected); see
        :func:`~pmctl.identify.data.read_table`.

    Returns
    -------
    StaticFit
        ``coeffs``, ``estimates`` (with ``stderr``, ``intervals``), residual
        RMS [N], the points used, the slack points ``dropped``, the pressure
        offset subtracted and ``plot()``.

    Raises
    ------
    ValueError
        Bad data (see :func:`~pmctl.identify.read_measurements`), an unknown
        ``spring``, fewer points than coefficients (6 for two ranges, 4 for
        one) once the slack points and those outside ``P_range`` are left
        out, or fewer than two pressure levels per line.

    Warns
    -----
    UserWarning
        When slack points are left out (how many, at which pressures, where
        the first is), when the fitted spring stiffness K(P) is not positive
        somewhere in the pressure range (slack points fitted?), when the
        breakpoint has fewer than two held levels on one side, and as
        :func:`~pmctl.identify.read_measurements` warns.
    pmctl.identify.IdentifiabilityWarning
        When the data do not determine P*: its uncertainty widens a spring
        coefficient's interval by more than half, or the two slopes differ by
        fewer than 3 standard errors (the message gives P*'s interval).

    Notes
    -----
    The residual is F_measured - (F0 + F1 P - K(P) x); see the module notes
    for the two-range parametrisation and the breakpoint search. A recorded
    pressure's noise moves the force by dF/dP = F1 - K1 x, so each point is
    weighted by 1 / (sigma_F^2 + (dF/dP sigma_P)^2), sigma_F estimated from the
    residual (two reweighting passes after ordinary least squares).

    Examples
    --------
    >>> import numpy as np
    >>> from pmctl import TABLE1
    >>> from pmctl.identify import fit_static, synthetic_static
    >>> points = synthetic_static(TABLE1["C"], pressures=np.arange(150e3, 451e3, 50e3))
    >>> fit = fit_static(points)
    >>> round(float(fit.estimates.values[-1]) / 1e3, 1)     # P* [kPa]
    224.8
    """
    if spring not in SPRING_LAWS:
        raise ValueError(f"spring must be one of {', '.join(map(repr, SPRING_LAWS))}, "
                         f"got {spring!r}")
    n_coeffs = 6 if spring == "two-range" else 4
    table = read_table(data, required=("P", "x", "F"), columns=columns, units=units,
                       min_rows=n_coeffs, sep=sep, decimal=decimal, comment=comment,
                       encoding=encoding, skiprows=skiprows, P_offset=P_offset)
    P, x, F = table["P"], table["x"], table["F"]
    keep = np.ones(P.size, dtype=bool)
    if P_range is not None:
        low, high = (float(p) for p in P_range)
        keep = (P >= low) & (P <= high)
        if keep.sum() < n_coeffs:
            raise ValueError(f"P_range {low:g}-{high:g} Pa keeps {keep.sum()} points; the "
                             f"{spring} fit needs at least {n_coeffs}")
    dropped = 0
    if min_force is not None:
        slack = keep & (F <= float(min_force))
        dropped = int(slack.sum())
        if dropped:
            _warn_slack(table, slack, keep, float(min_force))
            keep &= ~slack
            if keep.sum() < n_coeffs:
                raise ValueError(f"{keep.sum()} points pull with more than {min_force:g} N "
                                 f"({dropped} slack points left out); the {spring} fit needs "
                                 f"at least {n_coeffs}")
    P, x, F = P[keep], x[keep], F[keep]
    levels = len(pressure_levels(P))
    if levels < (4 if spring == "two-range" else 2):
        raise ValueError(f"the {spring} spring law needs points at {4 if n_coeffs == 6 else 2} "
                         f"or more held pressures (two per line), got {levels}")
    # ordinary least squares, then weighted by each point's noise: the force sensor's,
    # plus the pressure sensor's through dF/dP (its share grows with the muscle's F1)
    sw = np.ones_like(P)
    q, J, residual, values = _fit(P, x, F, spring, sw)
    dof = max(P.size - len(q), 1)
    sigma_P = held_pressure_noise(P) if pressure_noise == "auto" else float(pressure_noise or 0)
    if sigma_P > 0.0:
        for _ in range(2):
            sw = _weights(P, x, residual, values, sigma_P, dof)
            q, J, residual, values = _fit(P, x, F, spring, sw)
    if spring == "two-range":
        p_star = q[-1]
        G = np.zeros((7, 6))
        G[[0, 1, 2, 3, 5, 6], [0, 1, 2, 3, 4, 5]] = 1.0
        G[4] = [0.0, 0.0, 1.0, p_star, -p_star, values["Km1"] - values["Kn1"]]   # d Kn0 / d(.)
        names = ("F0", "F1", "Km0", "Km1", "Kn0", "Kn1", "P_star")
        reported = [*values.values(), p_star]
    else:
        G = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1],
                      [0, 0, 1, 0], [0, 0, 0, 1]], float)
        names, reported = tuple(values), list(values.values())
    est = estimates(names, q, -J * sw[:, None], residual * sw,
                    transform=(names, reported, G))
    # a spring line is seen through K x: its middle pressure is weighted by x^2
    below = P < (p_star if spring == "two-range" else np.inf)
    centres = {"F0": P.mean(), "Km0": _weighted_mean(P, x**2, below),
               "Kn0": _weighted_mean(P, x**2, ~below)}
    warn_correlated(_without_derived(est, spring), centres)
    if spring == "two-range":
        est, widened, slopes_sd = _profiled(est, P, x, F, sw, residual)
        _warn_breakpoint_edge(p_star, P)
        _warn_breakpoint_loose(est, widened, slopes_sd)
    _warn_negative_spring(values, P, dropped, min_force)
    rms = float(np.sqrt(np.mean(residual**2)))
    coeffs = CoefficientSet(
        {**values, **_NO_DAMPING, **dict(damping or {})},
        pressure_range=(float(P.min()), float(P.max())),
        provenance=fits_provenance(None, "static", fit_record(
            est, method="pmctl.identify.fit_static", sources=[data], quantities=("P", "x", "F"),
            columns=columns, units=units, residual_rms=rms, residual_unit="N", spring=spring,
            points=int(P.size), P_range_Pa=P_range, min_force_N=min_force,
            slack_dropped=dropped, P_offset_Pa=table.P_offset)))
    # each point's noise [N], which weighs the points in a joint dynamic fit: over the
    # degrees of freedom, as the covariance counts them (the RMS would be sqrt(dof / n) short)
    sigma = (1.0 / sw if sigma_P > 0.0
             else np.full_like(P, math.sqrt(float(residual @ residual) / dof)))
    return StaticFit(coeffs, est, rms, {"P": P, "x": x, "F": F, "residual": residual,
                                        "sigma": sigma}, spring, dropped, table.P_offset)


def _warn_slack(table, slack, considered, min_force):
    """Say how many slack points are left out, at which held pressures, and where the first is."""
    index = np.flatnonzero(considered)
    P = table["P"][index]
    parts = []
    for level in pressure_levels(P):
        n = int(slack[index[level]].sum())
        if n:
            parts.append(f"{P[level].mean() / 1e3:.4g} kPa ({n} of {level.size})")
    shown = ", ".join(parts[:6]) + (", ..." if len(parts) > 6 else "")
    warnings.warn(f"{int(slack.sum())} of {index.size} points have a force of at most "
                  f"{min_force:g} N (the muscle slack, not taut) and are left out of the static "
                  f"fit: at {shown}; the first at {table.where(int(np.argmax(slack)))}; "
                  "min_force=None keeps them", UserWarning, stacklevel=3)


def _warn_negative_spring(values, P, dropped, min_force):
    """Warn when the fitted stiffness K(P) is not positive at some pressure of the fit."""
    from ..model.laws import spring_coefficients  # noqa: PLC0415

    grid = np.linspace(float(P.min()), float(P.max()), 101)
    K0, K1 = spring_coefficients(grid, values)
    K = K0 + K1 * grid
    if np.all(K > 0.0):
        return
    i = int(np.argmin(K))
    cause = ("slack points, kept by min_force=None" if min_force is None
             else "slack points whose force reads above min_force (raise it above the force "
                  "noise)" if dropped else "slack points, or a column in other units than "
                  "declared")
    warnings.warn(f"the fitted spring stiffness K(P) is {K[i]:.4g} N/m at {grid[i] / 1e3:.4g} "
                  f"kPa, not positive: the muscle would push as it contracts; likely causes: "
                  f"{cause}", UserWarning, stacklevel=3)


def _warn_breakpoint_edge(p_star, P):
    """Warn when fewer than two held pressures lie on one side of the breakpoint P*."""
    levels = [float(P[level].mean()) for level in pressure_levels(P)]
    below = sum(level < p_star for level in levels)
    above = len(levels) - below
    if min(below, above) >= 2:
        return
    side = "below" if below < 2 else "above"
    warnings.warn(f"the breakpoint P* = {p_star / 1e3:.4g} kPa has {min(below, above)} held "
                  f"pressure(s) {side} it (of {len(levels)}): the data barely show a second "
                  "spring line there; record two or more pressures on each side, or fit "
                  "spring='one-range'", UserWarning, stacklevel=3)


def _slopes_apart(est):
    """By how many (Gauss-Newton) standard errors the two spring lines' slopes differ."""
    i, j = est.names.index("Km1"), est.names.index("Kn1")
    gap = est.values[j] - est.values[i]
    sd = np.sqrt(est.covariance[i, i] + est.covariance[j, j] - 2 * est.covariance[i, j])
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(abs(gap) / sd) if sd > 0 else math.inf


def _profiled(est, P, x, F, sw, residual):
    """The two-range estimates with the breakpoint's own uncertainty.

    Profile-likelihood intervals over P* (see :mod:`pmctl.identify._breakpoint`), not one
    parabola's: the residual has a minimum in each gap between held levels. Returns the
    estimates, how many times the widest spring interval grew, and by how many standard
    errors the two slopes differ.
    """
    s2 = float((residual * sw) @ (residual * sw)) / max(est.dof, 1)
    bounds = breakpoint_intervals(P, x, F, sw, est.values, s2, est.dof, breakpoint_span(P),
                                  est.stderr["P_star"])
    slopes_sd = _slopes_apart(est)
    if bounds is None:
        return est, 1.0, slopes_sd
    return _with_bounds(est, bounds), _widening(est, bounds), slopes_sd


def _widening(est, bounds):
    """How many times the widest spring coefficient's profiled interval is the step's."""
    gn = est.intervals
    ratios = [(bounds[k][1] - bounds[k][0]) / (gn[k][1] - gn[k][0])
              for k in ("Km0", "Km1", "Kn0", "Kn1") if gn[k][1] > gn[k][0]]
    return max(ratios, default=1.0)


def _warn_breakpoint_loose(est, widened, slopes_sd):
    """Warn when P* widens a spring interval by half or the slopes are within 3 stderr."""
    if widened <= 1.5 and slopes_sd > 3.0:
        return
    low, high = est.intervals["P_star"]
    warnings.warn(f"the breakpoint P* = {est.values[-1] / 1e3:.4g} kPa is not determined by "
                  f"these data (95 % interval {low / 1e3:.4g}-{high / 1e3:.4g} kPa; the two "
                  f"spring lines' slopes differ by {slopes_sd:.2g} standard errors): the spring "
                  f"coefficients' intervals, profiled over P*, are up to {widened:.2g} times as "
                  "wide as P* held at its best value would give; record more held pressures "
                  "about P*, or fit spring='one-range'", IdentifiabilityWarning, stacklevel=3)


def _weighted_mean(values, weights, where):
    w = weights * where
    return float(values @ w / w.sum()) if w.sum() > 0 else float(values.mean())


def _without_derived(est, spring):
    """The coefficients as Table 1 writes them, without P* (two lines) or the copy Kn (one).

    Each line then has its own offset and gain, which the identifiability check
    judges about the middle of that line's pressures.
    """
    keep = [0, 1, 2, 3, 4, 5] if spring == "two-range" else [0, 1, 2, 3]
    return Estimates(tuple(est.names[i] for i in keep), est.values[keep],
                     est.covariance[np.ix_(keep, keep)], est.dof)


def _with_bounds(est, bounds):
    """The estimates with ``bounds`` as their intervals, each variance scaled to match.

    The standard error becomes the interval's half width over Student's t; the
    correlations stay those of the Gauss-Newton step.
    """
    t = stats.t.ppf(0.975, max(est.dof, 1))
    sd = np.sqrt(np.diag(est.covariance))
    wanted = np.array([(bounds[n][1] - bounds[n][0]) / (2 * t) for n in est.names])
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where((sd > 0) & np.isfinite(sd), wanted / sd, 1.0)
    return Estimates(est.names, est.values, est.covariance * np.outer(ratio, ratio), est.dof,
                     bounds)
