"""Static fit: exact on noise-free points, honest intervals with rig-like noise."""

import numpy as np
import pytest
from identify_cases import MUSCLES, STATIC_KEYS, STATIC_PRESSURES, inside
from matplotlib.figure import Figure

from pmctl import TABLE1, muscle_plant, spring_breakpoint
from pmctl.identify import RIG_NOISE, fit_static, measurement_noise, synthetic_static


@pytest.mark.parametrize(("name", "coeffs", "spring", "mass"),
                         [("Table 1 C", TABLE1["C"], "two-range", 3.0), *MUSCLES])
def test_noise_free_points_give_the_coefficients_to_1e_9(name, coeffs, spring, mass):
    fit = fit_static(synthetic_static(coeffs, STATIC_PRESSURES), spring=spring)
    for key in STATIC_KEYS:
        assert fit.coeffs[key] == pytest.approx(coeffs[key], rel=1e-9), key
    assert spring_breakpoint(fit.coeffs) == pytest.approx(spring_breakpoint(coeffs), rel=1e-9)
    assert fit.residual_rms < 1e-9 * max(abs(coeffs["F0"]), 1.0)
    # the result is a coefficient set the blocks take; damping is 0 until a dynamic fit
    assert muscle_plant(fit.coeffs, M=mass).params["plant.B0i"] == 0.0
    assert fit.coeffs.pressure_range == (STATIC_PRESSURES[0], STATIC_PRESSURES[-1])


@pytest.mark.parametrize(("name", "coeffs", "spring", "mass"), MUSCLES)
def test_intervals_are_honest_over_20_seeds(name, coeffs, spring, mass):
    truth = synthetic_static(coeffs, STATIC_PRESSURES)
    hits = dict.fromkeys(STATIC_KEYS, 0)
    values, stderr = [], []
    for seed in range(20):
        fit = fit_static(measurement_noise(truth, RIG_NOISE, seed=seed), spring=spring)
        for key, ok in inside(fit, coeffs, STATIC_KEYS).items():
            hits[key] += ok
        values.append([fit.coeffs[k] for k in STATIC_KEYS])
        stderr.append([fit.stderr[k] for k in STATIC_KEYS])
    assert min(hits.values()) >= 17, hits
    # honest, not just wide: the stated standard errors match the spread of the estimates
    ratio = np.mean(stderr, axis=0) / np.std(values, axis=0, ddof=1)
    assert np.all((ratio > 0.6) & (ratio < 1.6)), dict(zip(STATIC_KEYS, ratio, strict=True))


def test_two_range_fit_finds_the_breakpoint_between_held_pressures():
    # Table 1's lines meet at 224.8 kPa, between the held 200 and 250 kPa
    fit = fit_static(synthetic_static(TABLE1["C"], np.arange(150e3, 451e3, 50e3)))
    assert fit.estimates.values[fit.estimates.names.index("P_star")] == pytest.approx(
        224.816e3, rel=1e-5)


def test_p_range_keeps_only_the_points_inside():
    points = synthetic_static(TABLE1["C"], np.arange(150e3, 451e3, 25e3))
    fit = fit_static(points, P_range=(150e3, 300e3))
    assert fit.points["P"].max() == 300e3
    assert fit.points["P"].size == 7 * 8


def test_plot_draws_every_pressure_level():
    fit = fit_static(synthetic_static(TABLE1["C"], np.arange(150e3, 451e3, 50e3)))
    fig = fit.plot()
    assert isinstance(fig, Figure)
    assert len(fig.axes[0].get_legend().get_texts()) == 7


def test_too_few_points_or_levels_are_errors():
    points = synthetic_static(TABLE1["C"], [200e3, 300e3])
    with pytest.raises(ValueError, match="needs points at 4 or more held pressures"):
        fit_static(points)
    with pytest.raises(ValueError, match="at least 6 are needed"):
        fit_static({k: v[:5] for k, v in points.items()})
    with pytest.raises(ValueError, match="spring must be one of 'two-range', 'one-range'"):
        fit_static(points, spring="three-range")
    with pytest.raises(ValueError, match="missing column 'F'"):
        fit_static({"P": points["P"], "x": points["x"]})
