r"""The pressure sensor's noise in the dynamic fit: its modes, their effect, the weighting.

The fit replays the low-pass filtered measured pressure, so the filtered sensor
noise F n drives the model too. Through the fitted model it moves the residual
by D a, with a ~ N(0, I) the noise's amplitudes on the cosine modes
(:func:`noise_modes`) and D the residual's response to each
(:func:`pressure_response`). The weighted residual's covariance is then

.. math::

    \Sigma = I + D D^T

(white position noise of unit weighted variance plus the replayed pressure
noise), which :class:`Whitening` inverts for the generalised least squares and
:func:`~pmctl.identify._output_error.covariance` propagates into the estimates.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.fft import idct

#: The filter's cosine modes kept: those below this multiple of its cutoff. Above it, the
#: order-8 Butterworth filter run forward and backward passes under 1.6e-5 of a mode
#: (|H|^2 = 1 / (1 + 2^16) at twice the cutoff).
MODE_LIMIT = 2.0

#: Members of one stacked replay when propagating pressure noise (bounds its memory).
_CHUNK = 256

#: Largest response matrix D (samples x modes) of one record that the weighting holds
#: (8 bytes each: 400 MB); a longer record is weighted as white noise, with a warning.
MAX_RESPONSES = 50_000_000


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


def noise_responses(problem, solution, r, sigma, smooth, cutoff, realisations=None, rng=None):
    """Chunks ``(dr, weight)`` of record ``r``'s residual response to its filtered noise.

    The weighted outer products, sum of weight dr dr^T, are the covariance
    sigma^2 D D^T of the weighted residual's change under the filtered white
    pressure noise of level ``sigma`` [Pa]: exactly, over :func:`noise_modes`
    (``realisations`` None; weight 1), or estimated from that many filtered draws
    from ``rng`` (weight 1 / realisations). The modes are replayed at about the
    amplitude of the filtered noise itself, the size the fit sees, and scaled
    back; :data:`_CHUNK` replays are stacked at a time, which bounds the memory.
    """
    t = problem.records[r]["t"]
    total = mode_count(t, cutoff) if realisations is None else realisations
    size = sigma * math.sqrt(max(total, 1))
    for first in range(0, total, _CHUNK):
        rows = range(first, min(first + _CHUNK, total))
        if realisations is None:
            dr = pressure_response(problem, solution, r, size * noise_modes(t, cutoff, smooth,
                                                                            rows))
            yield dr * (sigma / size), 1.0
        else:
            draws = smooth(rng.normal(0.0, sigma, (len(rows), t.size)), t)
            yield pressure_response(problem, solution, r, draws), 1.0 / realisations


@dataclass(frozen=True)
class Whitening:
    r"""W = (I + D D^T)^(-1/2) of each record's weighted residual; None: white (W = I).

    With D = U S V^T (thin SVD), W = I - U diag(1 - (1 + s^2)^(-1/2)) U^T.
    ``bases`` holds U and ``shrink`` the diagonal, per record; ``sizes`` the
    records' sample counts (the residual's rows, then any static rows).
    """

    bases: tuple
    shrink: tuple
    sizes: tuple

    @classmethod
    def of(cls, responses, sizes):
        """From each record's response matrix D (samples x modes; None: white) and size."""
        bases, shrink = [], []
        for D in responses:
            if D is None:
                bases.append(None)
                shrink.append(None)
                continue
            U, s, _ = np.linalg.svd(D, full_matrices=False)
            bases.append(U)
            shrink.append(1.0 - 1.0 / np.sqrt(1.0 + s**2))
        return cls(tuple(bases), tuple(shrink), tuple(sizes))

    def apply(self, values):
        """W times ``values`` (rows: the records' samples, then static rows, left as they are)."""
        out, offset = np.array(values, dtype=float, copy=True), 0
        for r, n in enumerate(self.sizes):
            out[offset:offset + n] = self.block(out[offset:offset + n], r)
            offset += n
        return out

    def block(self, values, r):
        """W_r times ``values``, rows: record ``r``'s samples."""
        U, c = self.bases[r], self.shrink[r]
        if U is None:
            return values
        coefficients = U.T @ values
        return values - U @ (c[:, None] * coefficients if values.ndim > 1 else c * coefficients)

    def removed(self):
        """tr(I - W^2) = sum s^2 / (1 + s^2): the residual's dimensions given to pressure noise."""
        return float(sum(np.sum(1.0 - (1.0 - c) ** 2) for c in self.shrink if c is not None))


def whitening(problem, solution, noise, smooth, cutoff, weighted):
    """The :class:`Whitening` of the fit's residual at ``solution``.

    Record r is whitened where ``weighted[r]`` (its pressure filtered, its noise
    level ``noise[r]`` [Pa] above 0); D is then the exact response to its noise
    modes (:func:`noise_responses`).
    """
    responses = []
    for r, rec in enumerate(problem.records):
        if not weighted[r]:
            responses.append(None)
            continue
        if rec["t"].size * mode_count(rec["t"], cutoff) > MAX_RESPONSES:
            warnings.warn(f"record {r} is too long ({rec['t'].size} samples) to weight its "
                          "pressure noise; its residual is weighted as white noise",
                          stacklevel=3)
            responses.append(None)
            continue
        chunks = [dr for dr, _ in noise_responses(problem, solution, r, noise[r], smooth,
                                                  cutoff)]
        responses.append(np.hstack(chunks))
    return Whitening.of(responses, [rec["t"].size for rec in problem.records])
