"""Least-squares statistics shared by the static and the dynamic fit."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats

#: Correlation above which two fitted coefficients count as not separately identifiable
#: (each straight line in P judged about the middle of its data's pressures).
CORRELATION_LIMIT = 0.99


class FitWarning(UserWarning):
    """A fit whose residual is far beyond the noise of its data: the model does not fit them."""


#: A fit is flagged (``fit.ok`` False) when the white part of its residual exceeds this many
#: times the position noise estimated from the records.
FIT_TOLERANCE = 3.0
#: Least position noise [m] a fit is judged against (0.1 um, below any muscle rig's sensor; the
#: replay's own error is about 2e-9 m at 2 ms steps), so that a noise-free record is not
#: flagged for the integrator's rounding.
NOISE_FLOOR = 1e-7


#: Normalisation of the fourth difference: for white noise of variance sigma^2 its variance
#: is 70 sigma^2 (the sum of the squared binomial coefficients 1, 4, 6, 4, 1).
_FOURTH_DIFFERENCE = math.sqrt(70.0)

#: The median of |z| for a standard normal z: the median absolute value's scale to sigma.
_MEDIAN_ABS_NORMAL = 0.6744897501960817

#: Fourth differences beyond this many of their standard deviations are steps, not noise.
_STEP_LIMIT = 4.0

#: Standard deviation of a standard normal truncated at +-4: 1 - 8 phi(4) / (2 Phi(4) - 1).
_TRUNCATED = math.sqrt(1.0 - 2.0 * _STEP_LIMIT * math.exp(-0.5 * _STEP_LIMIT**2)
                       / math.sqrt(2.0 * math.pi) / math.erf(_STEP_LIMIT / math.sqrt(2.0)))


def white_noise_level(values):
    """Standard deviation of a uniformly sampled signal's white noise, robust to steps.

    The fourth difference removes everything a cubic describes over five
    samples (held levels, ramps, a slow chirp's curvature: a sinusoid of f Hz
    sampled every dt keeps (2 pi f dt)^4 of its amplitude) and leaves white
    noise of variance 70 sigma^2. Its median absolute value over 0.6745 gives a
    first, robust estimate; the RMS of the differences within 4 of their
    standard deviations (corrected for the truncation) then gives sigma with
    the efficiency of an RMS. A step, or a kink of the signal, changes only the
    five differences around it, so steps do not fool it while they touch under
    a tenth of the samples; a signal exactly
    held between steps (noise-free) gives 0. What the signal itself keeps of
    its fourth difference counts as noise: sample ten times faster than the
    signal's fastest content.

    Parameters
    ----------
    values : array_like
        The samples, in any unit.

    Returns
    -------
    float
        sigma, in the unit of ``values``; 0 for fewer than six samples.

    Examples
    --------
    >>> import numpy as np
    >>> from pmctl.identify._stats import white_noise_level
    >>> steps = np.repeat([200e3, 350e3, 250e3], 2000)          # three held levels [Pa]
    >>> noisy = steps + np.random.default_rng(0).normal(0.0, 1e3, steps.size)
    >>> white_noise_level(steps), round(white_noise_level(noisy), -2)
    (0.0, 1000.0)
    """
    values = np.asarray(values, float)
    if values.size < 6:
        return 0.0
    d4 = np.diff(values, 4)
    rough = float(np.median(np.abs(d4))) / _MEDIAN_ABS_NORMAL
    if rough == 0.0:
        return 0.0
    kept = d4[np.abs(d4) <= _STEP_LIMIT * rough]
    return float(np.sqrt(np.mean(kept**2)) / _TRUNCATED / _FOURTH_DIFFERENCE)


class IdentifiabilityWarning(UserWarning):
    """Two fitted coefficients are so correlated that the data cannot tell them apart."""


@dataclass(frozen=True)
class Estimates:
    """Values, standard errors, 95 % intervals and correlations of fitted parameters.

    Parameters
    ----------
    names : tuple of str
        Parameter names (coefficient keys, ``P_star``).
    values : numpy.ndarray
        Fitted values, in the SI unit of each.
    covariance : numpy.ndarray
        Their covariance matrix (inf on the diagonal for a parameter the data
        do not depend on).
    dof : int
        Degrees of freedom of the residual, n - p (for Student's t).
    bounds : mapping, optional
        95 % intervals ``{name: (low, high)}`` that are not value +/- t stderr
        (profile-likelihood intervals of a parameter the residual does not
        depend on smoothly, such as a breakpoint); the others are.
    """

    names: tuple
    values: np.ndarray
    covariance: np.ndarray
    dof: int
    bounds: dict | None = None

    @property
    def stderr(self) -> dict:
        """Standard error of each parameter: ``{name: value}``."""
        return dict(zip(self.names, np.sqrt(np.diag(self.covariance)), strict=True))

    @property
    def intervals(self) -> dict:
        """95 % interval of each parameter: ``{name: (low, high)}`` (Student's t)."""
        half = stats.t.ppf(0.975, max(self.dof, 1)) * np.sqrt(np.diag(self.covariance))
        out = {n: (v - h, v + h) for n, v, h in zip(self.names, self.values, half, strict=True)}
        return {**out, **(self.bounds or {})}

    @property
    def correlation(self) -> np.ndarray:
        """Correlation matrix of the parameters (0 where a variance is infinite)."""
        sd = np.sqrt(np.diag(self.covariance))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = self.covariance / np.outer(sd, sd)
        corr[~np.isfinite(corr)] = 0.0
        return corr


def transformed(G, cov):
    """G C G^T, where a parameter of infinite variance makes each that depends on it infinite."""
    infinite = np.isinf(np.diag(cov))
    out = G @ np.where(np.isinf(cov), 0.0, cov) @ G.T
    undetermined = np.any(G[:, infinite] != 0.0, axis=1)
    out[undetermined, :] = out[:, undetermined] = 0.0
    out[undetermined, undetermined] = np.inf
    return out


def estimates(names, values, jacobian, residuals, *, keep=None, transform=None, s2=None,
              extra=None) -> Estimates:
    """Gauss-Newton covariance s^2 (J^T J)^-1 of a least-squares fit, optionally transformed.

    ``jacobian`` is d(residual)/d(parameter) at the solution (n x p); the residual
    variance s^2 = RSS / (n - p) unless given. ``extra`` (p x p) is added, for a
    part of the residual that is not white (see :mod:`pmctl.identify.dynamic`).
    ``keep`` selects the parameters to report (others, such as initial states, are
    nuisance parameters that still count in n - p). ``transform`` = (names,
    values, G) reports g(theta) with covariance G C G^T.
    """
    J = np.asarray(jacobian, float)
    n, p = J.shape
    dof = n - p
    s2 = float(residuals @ residuals) / max(dof, 1) if s2 is None else float(s2)
    # scale columns so that the inverse is well conditioned whatever the units; a
    # parameter the residual does not depend on has no information: infinite variance
    scale = np.linalg.norm(J, axis=0)
    seen = scale > 0.0
    cov = np.full((p, p), 0.0)
    Js = J[:, seen] / scale[seen]
    # (J^T J)^-1 from the SVD; a direction the data do not determine (a singular value
    # under 1e-12 of the largest) leaves the parameters it involves with infinite variance
    _, S, Vt = np.linalg.svd(Js, full_matrices=False)
    kept = S > 1e-12 * S[0] if S.size else S > 0
    inverse = (Vt[kept].T / S[kept] ** 2) @ Vt[kept] / np.outer(scale[seen], scale[seen]) * s2
    lost = np.any(np.abs(Vt[~kept]) > 1e-6, axis=0)
    inverse[lost, :] = inverse[:, lost] = 0.0
    inverse[lost, lost] = np.inf
    cov[np.ix_(seen, seen)] = inverse
    cov[~seen, ~seen] = np.inf
    if extra is not None:
        cov = cov + extra
    keep = np.arange(p) if keep is None else np.asarray(keep)
    cov, values = cov[np.ix_(keep, keep)], np.asarray(values, float)[keep]
    if transform is not None:
        names, values, G = transform
        cov = transformed(G, cov)
    return Estimates(tuple(names), np.asarray(values, float), cov, dof)


#: Offset and gain of each straight line in P: (offset, gain) keys.
LINES = (("F0", "F1"), ("Km0", "Km1"), ("Kn0", "Kn1"), ("B0i", "B1i"), ("B0d", "B1d"))


def centred(est: Estimates, centres) -> Estimates:
    """The same estimates with each line's offset moved to its centre pressure.

    ``centres`` maps an offset key (``"Km0"``) to a pressure P_c [Pa]; the offset
    X0 becomes X0 + X1 P_c, the line's value at P_c. An offset at P = 0, far from
    the data, correlates with its gain only because of how the line is written.
    """
    G = np.eye(len(est.names))
    index = {n: i for i, n in enumerate(est.names)}
    for offset, gain in LINES:
        if offset in index and gain in index and offset in centres:
            G[index[offset], index[gain]] = centres[offset]
    return Estimates(est.names, G @ est.values, transformed(G, est.covariance), est.dof)


def warn_correlated(est: Estimates, centres=None, stacklevel=3) -> list:
    """Warn once per pair of coefficients correlated beyond :data:`CORRELATION_LIMIT`.

    Correlations are judged with each line written about its centre pressure
    (:func:`centred`). Also warns about a coefficient the data do not depend on.
    """
    for name, var in zip(est.names, np.diag(est.covariance), strict=True):
        if not np.isfinite(var):
            warnings.warn(f"coefficient {name} has no effect on these data and cannot be "
                          "identified from them (for a deflation coefficient: the data have "
                          "no deflation; fix it or record more)", IdentifiabilityWarning,
                          stacklevel=stacklevel)
    judged = centred(est, centres or {})
    corr = judged.correlation
    pairs = [(est.names[i], est.names[j], corr[i, j]) for i in range(len(est.names))
             for j in range(i + 1, len(est.names)) if abs(corr[i, j]) > CORRELATION_LIMIT]
    for a, b, rho in pairs:
        warnings.warn(f"coefficients {a} and {b} are not separately identifiable from these "
                      f"data (correlation {rho:+.4f} with each line taken about the middle of "
                      "its pressures); their intervals are wide together. Record over a wider "
                      "pressure range, or fix one of them.",
                      IdentifiabilityWarning, stacklevel=stacklevel)
    return pairs


def warn_undetermined(est: Estimates, typical, stacklevel=3) -> list:
    """Warn about coefficients whose 95 % interval is wider than their typical size.

    ``typical`` maps a name to the size the coefficient has in a muscle of this
    scale; an interval as wide as that means the data hardly see the coefficient
    (for example deflation damping in a record that only inflates).
    """
    loose = []
    for name, (low, high) in est.intervals.items():
        if np.isfinite(high - low) and 0.5 * (high - low) > typical[name]:
            loose.append(name)
            warnings.warn(f"coefficient {name} is hardly seen by these data: its 95 % interval "
                          f"[{low:.4g}, {high:.4g}] is wider than its typical size "
                          f"{typical[name]:.3g}; record more (for a deflation coefficient: "
                          "deflate too), or fix it", IdentifiabilityWarning,
                          stacklevel=stacklevel)
    return loose
