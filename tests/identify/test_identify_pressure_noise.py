"""The pressure sensor's noise in the dynamic fit: its modes, the weighting, the covariance."""

import numpy as np
import pytest
from identify_cases import NOISY_RTOL, records

from pmctl.identify import RIG_NOISE, _pressure_noise, fit_dynamic, measurement_noise
from pmctl.identify._pressure_noise import MODE_LIMIT, Whitening, noise_modes, pressure_response
from pmctl.identify.dynamic import _lowpass

DAMPING = ("B0i", "B1i", "B0d", "B1d")


def truth():
    """Table 1 C's chirp and triangle records (3 and 6 kg), simulated for adding noise to."""
    return records(-1, rtol=NOISY_RTOL)


@pytest.mark.slow
def test_pressure_noise_moves_the_estimates_as_the_covariance_propagates_it():
    # The pressure-noise part of the covariance is E[d d^T] over the filtered noise, with
    # d = -A dr, A = (J_w^T J_w)^-1 J_w^T W the estimator's gain (J_w = W J) and dr the
    # residual's change under it. That is right only if the estimates respond to the noise
    # linearly; a refit on a record with one such noise added is how they really respond.
    # The ordinary fit (W = I) is checked: the generalised one computes W from the data's
    # own rough fit, so a refit also moves W, by a second-order amount that the coverage
    # benchmark measures (benchmarks/identify_coverage.py --linear)
    sigma, seed = 1e3, 7
    base = [measurement_noise(r, {"x": 10e-6}, seed=i) for i, r in enumerate(truth())]
    # the filter keeps the modes to a few hundred (the same propagation runs without it,
    # over the modes the muscle responds to, some thousands for these 10 s records)
    kw = {"M": [3.0, 6.0], "static": "C", "pressure_noise": sigma, "estimator": "ols",
          "pressure_cutoff": "auto"}
    fit0 = fit_dynamic(base, **kw)
    rng = np.random.default_rng(seed)
    draws = [rng.normal(0.0, sigma, r["P"].size) for r in base]
    noisy = [{**r, "P": r["P"] + d} for r, d in zip(base, draws, strict=True)]
    fit1 = fit_dynamic(noisy, **kw)
    problem, solution = fit0._problem, fit0._solution
    dr = np.concatenate([pressure_response(problem, solution, r,
                                           fit0._smooths[r](d, rec["t"])[None])
                         for r, (rec, d) in enumerate(zip(problem.records, draws,
                                                          strict=True))])[:, 0]
    predicted = -np.linalg.lstsq(solution.jacobian, dr, rcond=None)[0][:len(DAMPING)]
    moved = np.array([fit1.coeffs[k] - fit0.coeffs[k] for k in DAMPING])
    stderr = np.array([fit0.stderr[k] for k in DAMPING])     # pressure noise included
    largest = np.max(np.abs(moved / stderr))
    assert largest > 0.5                                       # the noise does move them
    # equal to first order: what is left is second order, a per cent or so of the move
    np.testing.assert_allclose(moved / stderr, predicted / stderr, atol=0.05 * largest)


def test_noise_modes_sum_to_the_filtered_noise_covariance():
    # F F^T, F the fit's filter as a matrix (its response to each unit sample), is the
    # covariance of filtered unit white noise; the kept modes must sum to it
    t = np.arange(1500) * 1e-3
    cutoff = 12.0
    F = _lowpass(np.eye(t.size), t, cutoff).T             # column i: response to sample i
    exact = F @ F.T
    modes = noise_modes(t, MODE_LIMIT * cutoff, lambda v, tt: _lowpass(v, tt, cutoff))
    assert modes.shape == (int(2 * 1.499 * MODE_LIMIT * cutoff) + 1, t.size)   # 72 of 1500
    error = modes.T @ modes - exact
    # all but the filter's start-up at the ends, a few 1e-3 of the first samples' variance
    assert np.linalg.norm(error) < 1e-3 * np.linalg.norm(exact)
    assert np.max(np.abs(np.diag(error))) < 5e-3 * np.max(np.diag(exact))


def test_whitening_inverts_the_residual_covariance():
    # W = (I + D D^T)^(-1/2) from the thin SVD of D: W (I + D D^T) W = I exactly, and
    # tr(I - W^2) = sum s^2 / (1 + s^2); a record without D and the static rows stay
    rng = np.random.default_rng(0)
    D = rng.normal(size=(300, 20)) * np.geomspace(0.05, 50.0, 20)
    weights = Whitening.of([D, None], [300, 40])
    W = weights.apply(np.eye(300 + 40 + 7))
    np.testing.assert_allclose(W[:300, :300] @ (np.eye(300) + D @ D.T) @ W[:300, :300],
                               np.eye(300), atol=1e-10)
    np.testing.assert_array_equal(W[300:, 300:], np.eye(47))
    assert not W[:300, 300:].any()
    s = np.linalg.svd(D, compute_uv=False)
    assert weights.removed() == pytest.approx(np.sum(s**2 / (1.0 + s**2)), rel=1e-12)


@pytest.mark.slow
def test_generalised_least_squares_reaches_the_gauss_markov_bound():
    # Weighted by the inverse of the residual's covariance, the estimates' covariance is
    # (J_w^T J_w)^-1 (Aitken), the smallest any linear unbiased estimator has; the fit
    # computes it as the sum of the position and the pressure noise's parts, with s^2 from
    # the whitened residual, so the two agree only if the noise is accounted for as it is
    base = [measurement_noise(r, RIG_NOISE, seed=20 + i) for i, r in enumerate(truth())]
    gls, ols = (fit_dynamic(base, M=[3.0, 6.0], static="C", estimator=e, pressure_cutoff="auto")
                for e in ("gls", "ols"))
    solution = gls._solution
    Jw = solution.weigh(solution.jacobian)
    bound = np.diag(np.linalg.inv(Jw.T @ Jw))[:len(DAMPING)]
    np.testing.assert_allclose(np.diag(gls.estimates.covariance), bound, rtol=0.03)
    for key in DAMPING:                          # never wider than ordinary least squares
        assert gls.stderr[key] < 1.02 * ols.stderr[key], key


@pytest.mark.slow
def test_a_record_too_long_to_weight_is_weighted_as_white_noise(monkeypatch):
    record = measurement_noise({k: v[:1500] for k, v in truth()[0].items()}, RIG_NOISE)
    kw = {"M": 3.0, "static": "C", "free": ("B0i",)}
    ols = fit_dynamic(record, estimator="ols", **kw)
    monkeypatch.setattr(_pressure_noise, "MAX_RESPONSES", 10)
    with pytest.warns(UserWarning, match="record 0 is too long"):
        gls = fit_dynamic(record, **kw)
    assert gls.coeffs["B0i"] == pytest.approx(ols.coeffs["B0i"], rel=1e-6)
    assert gls.stderr["B0i"] == pytest.approx(ols.stderr["B0i"], rel=1e-6)


@pytest.mark.slow
def test_unfiltered_pressure_noise_is_propagated_over_the_modes_the_muscle_responds_to():
    # the pressure as measured: the exact sum over the cosine modes below 6 times the
    # highest natural frequency against 400 unfiltered draws (all frequencies), whose
    # standard error carries a Monte Carlo error of 1 / sqrt(800) = 3.5 %: within 4 of those
    record = measurement_noise({k: v[:1500] for k, v in truth()[0].items()}, RIG_NOISE)
    kw = {"M": 3.0, "static": "C", "free": ("B0i",), "pressure_cutoff": None,
          "estimator": "ols"}
    exact, drawn, without = (fit_dynamic(record, pressure_noise=n, realisations=r, **kw)
                             for n, r in ((1e3, None), (1e3, 400), (None, None)))
    assert exact.coeffs["B0i"] == drawn.coeffs["B0i"]          # same fit, other intervals
    assert exact.stderr["B0i"] == pytest.approx(drawn.stderr["B0i"], rel=0.14)
    assert exact.stderr["B0i"] > 2 * without.stderr["B0i"]


@pytest.mark.slow
def test_exact_pressure_noise_covariance_agrees_with_noise_draws():
    # the exact sum over modes against 1500 filtered draws, whose standard errors carry a
    # Monte Carlo error of 1 / sqrt(3000) = 1.8 %: within 4 of those
    # (the ordinary fit, where the pressure noise is most of the variance; the generalised
    # one propagates it by the same code)
    base = [measurement_noise(r, RIG_NOISE, seed=i) for i, r in enumerate(truth())]
    exact, drawn = (fit_dynamic(base, M=[3.0, 6.0], static="C", realisations=n,
                                estimator="ols", pressure_cutoff="auto") for n in (None, 1500))
    assert exact.coeffs["B0i"] == drawn.coeffs["B0i"]          # same fit, other intervals
    for key in DAMPING:
        assert exact.stderr[key] == pytest.approx(drawn.stderr[key], rel=0.073), key
    # and the pressure noise is a large part of them: without it they are much narrower
    without = fit_dynamic(base, M=[3.0, 6.0], static="C", pressure_noise=None, estimator="ols",
                          pressure_cutoff="auto")
    assert max(without.stderr[k] / exact.stderr[k] for k in DAMPING) < 0.7
