"""Dynamic fit: exact on noise-free records, honest and predictive with rig-like noise."""

import dataclasses
import re
import warnings

import numpy as np
import pytest
from identify_cases import MUSCLES, NOISY_RTOL, STATIC_PRESSURES, inside, records
from matplotlib.figure import Figure

from pmctl import (
    COEFFICIENT_KEYS,
    TABLE1,
    closed_loop,
    friction,
    metrics,
    muscle_plant,
    ndo,
    pbc_controller,
    simulate,
)
from pmctl.identify import (
    FIT_TOLERANCE,
    RIG_NOISE,
    FitWarning,
    IdentifiabilityWarning,
    excitation_profile,
    fit_dynamic,
    fit_static,
    measurement_noise,
    synthetic_record,
    synthetic_static,
)

DAMPING = ("B0i", "B1i", "B0d", "B1d")
NO_DAMPING = dict.fromkeys(DAMPING, 0.0)


@pytest.mark.slow
def test_noise_free_records_give_table1_damping_to_1e_6():
    # static coefficients exact, damping unknown (0): the four damping coefficients come back
    fit = fit_dynamic(list(records(-1)), M=[3.0, 6.0], static={**TABLE1["C"], **NO_DAMPING},
                      pressure_cutoff=None, max_step=1e-3)
    for key in DAMPING:
        assert fit.coeffs[key] == pytest.approx(TABLE1["C"][key], rel=1e-6), key
    assert fit.residual_rms < 1e-9
    assert fit.ok                                 # judged against the 0.1 um floor
    assert fit.noise_ratio < 0.01


@pytest.mark.slow
def test_noise_free_joint_fit_of_a_one_line_muscle_to_1e_6():
    _name, coeffs, spring, mass = MUSCLES[1]
    # the model's points below the force threshold (F <= 0) are kept: noise-free, they are
    # the model's own, and dropping them would only take information away
    static = fit_static(synthetic_static(coeffs, STATIC_PRESSURES), spring=spring,
                        min_force=None)
    free = [k for k in COEFFICIENT_KEYS if k not in ("Kn0", "Kn1")]   # one line: Kn is Km
    fit = fit_dynamic(list(records(1)), M=[mass, 2 * mass], static=static, free=free,
                      pressure_cutoff=None, max_step=1e-3)
    for key in COEFFICIENT_KEYS:
        assert fit.coeffs[key] == pytest.approx(coeffs[key], rel=1e-6), key


@pytest.fixture(scope="module")
def noisy_fit():
    """Muscle 'half' (0.5 x Table 1): noisy static test and two noisy records, all refitted."""
    _name, coeffs, spring, mass = MUSCLES[0]
    # all points kept: dropping those whose *noisy* force is <= 0 censors the points near the
    # force threshold, which biases F0 (by about a standard error on this muscle, whose
    # 150 kPa level lies just under its 157 kPa threshold)
    static = fit_static(measurement_noise(synthetic_static(coeffs, STATIC_PRESSURES), RIG_NOISE,
                                          seed=11), spring=spring, min_force=None)
    truth = records(0, dt=1e-3, T=20.0, bandwidth=0.2, rtol=NOISY_RTOL)
    noisy = [measurement_noise(r, RIG_NOISE, seed=i) for i, r in enumerate(truth)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # smooth, slow profiles (0.2 Hz, under a twelfth of the natural frequency): the
        # filter they are designed for takes most of the pressure noise out
        fit = fit_dynamic(noisy, M=[mass, 2 * mass], static=static, free=COEFFICIENT_KEYS,
                          pressure_cutoff="auto")
    return coeffs, mass, static, fit


@pytest.mark.slow
def test_noisy_fit_is_honest_and_predicts_a_held_out_record(noisy_fit):
    coeffs, mass, _, fit = noisy_fit
    assert all(inside(fit, coeffs, COEFFICIENT_KEYS).values())
    # the pressure noise is accounted for: the residual is the position noise and what
    # 1 kPa of pressure noise moves the model by, not model error
    assert fit.pressure_noise == pytest.approx((1e3, 1e3), rel=0.05)
    # what the pressure noise does not explain is the 10 um of position noise, no more
    assert fit.position_noise == pytest.approx((10e-6, 10e-6), rel=0.05)
    assert fit.ok
    assert fit.noise_ratio == pytest.approx(1.0, abs=0.1)
    profile = excitation_profile("steps", (100e3, 600e3), T=20.0, dt=1e-3, seed=5,
                                 bandwidth=0.2, settle=0.5)
    held = synthetic_record(coeffs, profile, M=mass, noise=RIG_NOISE, seed=99, rtol=NOISY_RTOL)
    check = fit.validate(held, M=mass)
    assert check.rms_error < 3 * RIG_NOISE["x"]
    assert check.max_abs_error < 15 * RIG_NOISE["x"]


@pytest.mark.slow
def test_damping_only_fit_carries_the_static_uncertainty():
    # the same exact static coefficients, once with a negligible covariance and once with
    # a large one: the damping held on them inherits that uncertainty, G C G^T
    record = {k: v[:3000] for k, v in records(-1, rtol=NOISY_RTOL)[0].items()}
    record = measurement_noise(record, {"x": 10e-6}, seed=3)
    exact = fit_static(measurement_noise(synthetic_static("C", STATIC_PRESSURES[1:8]),
                                         {"F": 1e-6}, seed=4), min_force=None)
    loose = dataclasses.replace(exact, estimates=dataclasses.replace(
        exact.estimates, covariance=exact.estimates.covariance * 1e10))
    kw = {"M": 3.0, "free": ("B0i", "B0d"), "pressure_cutoff": None}
    # the static fit has no damping, so B1i and B1d are held at 0 where Table 1 has them:
    # the model cannot fit the record to its noise (3.7 times it), and says so
    with pytest.warns(FitWarning, match="does not fit"):
        tight = fit_dynamic(record, static=exact, **kw)
    # held on coefficients 1e5 times as uncertain, the damping offsets move with them: the fit
    # says they are hardly seen, or not separately
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wide = fit_dynamic(record, static=loose, **kw)
    assert any(issubclass(w.category, IdentifiabilityWarning) for w in caught)
    assert not tight.ok
    assert tight.coeffs["B0i"] == wide.coeffs["B0i"]           # same fit, other intervals
    for key in ("B0i", "B0d"):
        assert wide.stderr[key] > 3 * tight.stderr[key]


@pytest.mark.slow
def test_a_fit_that_does_not_fit_says_so():
    """A mass 3 % off: the residual is many times the position noise, and the fit is flagged."""
    profile = excitation_profile("triangle", (150e3, 400e3), T=6.0, dt=4e-3, bandwidth=0.5,
                                 settle=0.2)
    record = synthetic_record("C", profile, M=3.0, noise={"x": 10e-6}, seed=1)
    right = fit_dynamic(record, M=3.0, static="C", free=("B0i", "B0d"), pressure_cutoff=None)
    assert right.ok
    assert right.noise_ratio == pytest.approx(1.0, abs=0.1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wrong = fit_dynamic(record, M=3.1, static="C", free=("B0i", "B0d"),
                            pressure_cutoff=None)
    messages = [str(w.message) for w in caught if issubclass(w.category, FitWarning)]
    assert any(re.match(r"the model does not fit the records: residual RMS .* um, its white "
                        r"part .* times the position noise .*the mass", m) for m in messages)
    assert not wrong.ok
    assert wrong.noise_ratio > FIT_TOLERANCE
    # the heavier mass asks for less inflation damping than the bound allows
    assert wrong.at_bounds
    assert any("ended at its physical bound" in m for m in messages)
    assert wrong.residual_rms > 3 * right.residual_rms


def test_a_record_without_deflation_cannot_identify_the_deflation_damping():
    t = np.arange(0.0, 4.0, 2e-3)
    rising = (t, 150e3 + 50e3 * t)                       # inflation only
    record = synthetic_record("C", rising, M=3.0, noise={"x": 10e-6})
    with pytest.warns(IdentifiabilityWarning, match="B0d is hardly seen by these data"):
        fit_dynamic(record, M=3.0, static="C", pressure_cutoff=None,
                    free=("B0i", "B0d"))


def test_plot_and_bad_arguments():
    record = {k: v[:1500] for k, v in records(-1, rtol=NOISY_RTOL)[0].items()}
    fit = fit_dynamic(record, M=3.0, static="C", free=("B0i",), pressure_cutoff=None)
    assert isinstance(fit.plot(), Figure)
    with pytest.raises(ValueError, match=r"M must be one mass > 0 kg or one per record \(1\)"):
        fit_dynamic(record, M=[3.0, 4.0], static="C")
    with pytest.raises(ValueError, match="free must be distinct coefficients"):
        fit_dynamic(record, M=3.0, static="C", free=("B2",))
    with pytest.raises(ValueError, match="without static coefficients every coefficient"):
        fit_dynamic(record, M=3.0, free=("B0i",))
    uneven = {**record, "t": record["t"] * (1.0 + 0.1 * record["t"])}
    with pytest.raises(ValueError, match="pressure filter needs uniformly sampled records"):
        fit_dynamic(uneven, M=3.0, static="C", free=("B0i",), pressure_cutoff=2.0)
    for bad in (0.0, -1e-3, float("nan"), True, "fine"):
        with pytest.raises(ValueError, match="max_step must be 'auto' or a step > 0 s"):
            fit_dynamic(record, M=3.0, static="C", free=("B0i",), max_step=bad)
    with pytest.raises(ValueError, match="the spring law is one line"):
        fit_dynamic(record, M=3.0, static=MUSCLES[1][1], free=("Kn0",))
    with pytest.raises(ValueError, match=r"realisations must be None \(exact\) or an integer "
                                         ">= 10, got 5"):
        fit_dynamic(record, M=3.0, static="C", free=("B0i",), realisations=5)
    with pytest.raises(ValueError, match="estimator must be 'gls' or 'ols', got 'wls'"):
        fit_dynamic(record, M=3.0, static="C", free=("B0i",), estimator="wls")


@pytest.mark.slow
def test_pbcndo_designed_on_fitted_coefficients_tracks_like_one_designed_on_the_truth(noisy_fit):
    coeffs, mass, _, fit = noisy_fit

    def rms(design):
        loop = closed_loop(pbc_controller(design, M=mass, eta_gain=50.0),
                           observer=ndo(design, M=mass, c2=200.0 * mass),
                           plant=muscle_plant(coeffs, M=mass), disturbance=friction(10.0))
        return metrics(simulate(loop, T=10.0))["rms_error"]

    assert rms(fit.coeffs) == pytest.approx(rms(coeffs), rel=0.10)


def test_spring_terms_freed_on_one_mass_without_the_static_points_are_refused():
    """At one mass the records trace one equilibrium: F and K x trade against each other."""
    record = {k: v[:500] for k, v in records(-1)[0].items()}
    with pytest.raises(ValueError, match=r"freeing F1, Km0 needs records at two or more masses, "
                                         r"or the static test in the fit .* all carry 3 kg"):
        fit_dynamic([record, record], M=3.0, static="C", free=("B0i", "F1", "Km0"))
