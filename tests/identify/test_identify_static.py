"""Static fit: exact on noise-free points, honest intervals with rig-like noise, slack left out."""

import re
import warnings

import numpy as np
import pytest
from identify_cases import MUSCLES, STATIC_KEYS, STATIC_PRESSURES, inside
from matplotlib.figure import Figure

from pmctl import TABLE1, muscle_plant, spring_breakpoint
from pmctl.identify import RIG_NOISE, fit_static, measurement_noise, synthetic_static


@pytest.mark.parametrize(("name", "coeffs", "spring", "mass"),
                         [("Table 1 C", TABLE1["C"], "two-range", 3.0), *MUSCLES])
def test_noise_free_points_give_the_coefficients_to_1e_9(name, coeffs, spring, mass):
    points = synthetic_static(coeffs, STATIC_PRESSURES)
    # every muscle here has its force threshold above 100 kPa: the synthetic points there
    # (and at 150 kPa for 'half') extrapolate the model to a pushing muscle, F < 0, which a
    # rig records as a slack muscle; they are left out, and the fit on the rest is exact
    slack = points["F"] <= 0.0
    assert 8 <= slack.sum() <= 16
    with pytest.warns(UserWarning, match=rf"^{slack.sum()} of {slack.size} points have a force "
                                         r"of at most 0 N \(the muscle slack, not taut\)"):
        fit = fit_static(points, spring=spring)
    assert fit.dropped == slack.sum()
    assert fit.points["P"].size == (~slack).sum()
    for key in STATIC_KEYS:
        assert fit.coeffs[key] == pytest.approx(coeffs[key], rel=1e-9), key
    assert spring_breakpoint(fit.coeffs) == pytest.approx(spring_breakpoint(coeffs), rel=1e-9)
    assert fit.residual_rms < 1e-9 * max(abs(coeffs["F0"]), 1.0)
    # the result is a coefficient set the blocks take; damping is 0 until a dynamic fit
    assert muscle_plant(fit.coeffs, M=mass).params["plant.B0i"] == 0.0
    assert fit.coeffs.pressure_range == (points["P"][~slack].min(), STATIC_PRESSURES[-1])


@pytest.mark.parametrize(("name", "coeffs", "spring", "mass"), MUSCLES)
def test_intervals_are_honest_over_20_seeds(name, coeffs, spring, mass):
    truth = synthetic_static(coeffs, STATIC_PRESSURES)
    hits = dict.fromkeys(STATIC_KEYS, 0)
    values, stderr = [], []
    for seed in range(20):
        # all points, the extrapolated ones below the force threshold too: the intervals of
        # the estimator are tested on points that follow the model. Leaving points out by
        # their noisy force (min_force) selects on the measured response, which biases any
        # least-squares fit (F0 by about one standard error on 'half', whose 150 kPa level
        # lies just below its 157 kPa threshold)
        fit = fit_static(measurement_noise(truth, RIG_NOISE, seed=seed), spring=spring,
                         min_force=None)
        for key, ok in inside(fit, coeffs, STATIC_KEYS).items():
            hits[key] += ok
        values.append([fit.coeffs[k] for k in STATIC_KEYS])
        stderr.append([fit.stderr[k] for k in STATIC_KEYS])
    assert min(hits.values()) >= 17, hits
    # honest, not just wide: the stated standard errors match the spread of the estimates
    ratio = np.mean(stderr, axis=0) / np.std(values, axis=0, ddof=1)
    assert np.all((ratio > 0.6) & (ratio < 1.6)), dict(zip(STATIC_KEYS, ratio, strict=True))


def _taut_points(coeffs):
    """The muscle's static points whose true force is above 5 times the force noise (as
    benchmarks/identify_coverage.py fits them): the same points for every seed."""
    points = synthetic_static(coeffs, STATIC_PRESSURES)
    keep = points["F"] > 5.0 * RIG_NOISE["F"]
    return {k: np.asarray(v)[keep] for k, v in points.items()}


def test_a_barely_determined_breakpoint_widens_the_spring_intervals_and_says_so():
    # 'half': of its taut points only two held levels (200, 250 kPa) lie below P* = 263.5
    # kPa, and the residual against P* has a minimum in the 250-300 and in the 300-350 kPa
    # gap that fit almost equally well. A step from the better one alone (Gauss-Newton)
    # left Km0 and Km1 8-10 standard errors from the truth on these two seeds, silently;
    # the intervals profiled over P* hold the truth, and the fit says P* is not determined
    _, coeffs, _, _ = MUSCLES[0]
    points = _taut_points(coeffs)
    truth = {**coeffs, "P_star": spring_breakpoint(coeffs)}
    for seed in (1001, 1003):
        with pytest.warns(UserWarning, match=r"the breakpoint P\* = 30\d(\.\d+)? kPa is not "
                                             r"determined by these data \(95 % interval "):
            fit = fit_static(measurement_noise(points, RIG_NOISE, seed=seed))
        assert 300e3 < fit.estimates.values[-1] < 350e3           # the other gap's minimum
        assert all(inside(fit, truth, ("Km0", "Km1")).values()), seed
    # over 100 seeds: the Gauss-Newton intervals held Km0 in about 55 % of them; a
    # profile-likelihood interval is not exact for a breakpoint (the residual is not
    # quadratic in it), 93 % over 400 seeds (docs/howto/identification.md); 88 of 100 is
    # 2 binomial standard errors under that
    hits = dict.fromkeys(("Km0", "Km1", "Kn0", "Kn1"), 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(1000, 1100):
            fit = fit_static(measurement_noise(points, RIG_NOISE, seed=seed))
            for key, ok in inside(fit, coeffs, hits).items():
                hits[key] += ok
    assert min(hits.values()) >= 88, hits


def test_a_well_determined_breakpoint_keeps_the_straight_line_intervals():
    # 'x10': three held levels below its P*, slopes far apart: the residual is quadratic in
    # P* about the best fit, where a profile-likelihood interval equals the Gauss-Newton
    # one, value +/- t stderr: symmetric about the estimate, and no warning
    _, coeffs, _, _ = MUSCLES[2]
    points = _taut_points(coeffs)
    fit = fit_static(measurement_noise(points, RIG_NOISE, seed=1000))
    for key, value in zip(fit.estimates.names, fit.estimates.values, strict=True):
        low, high = fit.intervals[key]
        assert (high - value) / (value - low) == pytest.approx(1.0, abs=0.1), key
    assert fit.intervals["P_star"][0] < spring_breakpoint(coeffs) < fit.intervals["P_star"][1]


def test_the_force_noise_is_estimated_over_the_degrees_of_freedom():
    # a one-range fit is linear in its 4 coefficients: over n points its residual sum of
    # squares has expectation (n - 4) sigma^2 (not n sigma^2), so the noise estimate that a
    # joint dynamic fit weighs the points by is unbiased in sigma^2 only over n - 4. With
    # n = 24, the RMS would be 1 - sqrt(20 / 24) = 9 % short; 300 seeds give the mean of
    # sigma^2 to sqrt(2 / 20 / 300) = 1.8 %
    _, coeffs, _, _ = MUSCLES[1]
    truth = synthetic_static(coeffs, STATIC_PRESSURES[-6:], contractions=np.linspace(0.0, 0.012, 4))
    assert truth["F"].size == 24
    assert np.all(truth["F"] > 0)
    noise = {"P": 0.0, "x": 0.0, "F": 2.0}
    variance = [np.mean(fit_static(measurement_noise(truth, noise, seed=seed), spring="one-range",
                                   pressure_noise=0.0).points["sigma"] ** 2)
                for seed in range(300)]
    assert np.mean(variance) == pytest.approx(noise["F"] ** 2, rel=0.06)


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


# -- a lab's file: slack rows, a pressure offset, semicolons and decimal commas -------------

#: The sensor's reading at 0 bar [kPa].
OFFSET_KPA = -1.3
HELD = np.arange(150e3, 451e3, 50e3)


def _lab_file(path, points, slack_rows=()):
    """A static test as lab software writes it: a preamble, semicolons, decimal commas,
    P in kPa read with the sensor's offset, x in mm; ``slack_rows`` (P [Pa], x [m], F [N])
    follow each level's points. Returns the file's lines."""
    lines = ["# static test, rig 3, 2026-05-01", "# load cell zeroed; pressure sensor not",
             "Druck [kPa];Weg [mm];Kraft [N]"]
    rows = [(p, x, f) for p, x, f in zip(points["P"], points["x"], points["F"], strict=True)]
    rows += list(slack_rows)
    for p, x, f in sorted(rows, key=lambda row: row[0]):
        cells = (p / 1e3 + OFFSET_KPA, x * 1e3, f)
        lines.append(";".join(repr(float(c)).replace(".", ",") for c in cells))
    path.write_text("\n".join(lines) + "\n", encoding="cp1252")
    return lines


LAB = {"columns": {"P": "Druck [kPa]", "x": "Weg [mm]", "F": "Kraft [N]"},
       "units": {"P": "kPa", "x": "mm"}}


def test_slack_rows_are_left_out_counted_and_the_fit_is_that_without_them(tmp_path):
    held = np.arange(175e3, 451e3, 25e3)              # the muscle taut at every point ...
    points = measurement_noise(synthetic_static(TABLE1["C"], held),
                               {**RIG_NOISE, "F": 0.5}, seed=3)
    assert points["F"].min() > 3.0                  # ... by 6 times the force noise
    # what a rig records where the muscle is not taut: the 0 bar level (the sensor reads
    # its offset), and contractions past the free one at the held pressures; the load
    # cell reads 0 and its noise
    rng = np.random.default_rng(0)
    slack = [(0.0, x, -abs(rng.normal(0.0, 2.0))) for x in np.linspace(0.0, 0.03, 6)]
    slack += [(p, 0.05, 0.0) for p in held[::2]]
    with_slack, without = tmp_path / "with_slack.csv", tmp_path / "without.csv"
    lines = _lab_file(with_slack, points, slack)
    _lab_file(without, points)
    first = next(i + 1 for i, line in enumerate(lines) if line.startswith("-1,3;"))
    with pytest.warns(UserWarning, match=rf"^{len(slack)} of {len(lines) - 3} points have a force "
                                         rf"of at most 0 N .* the first at file .*with_slack.csv, "
                                         rf"line {first}; min_force=None keeps them$"):
        fit = fit_static(with_slack, P_offset="auto", **LAB)
    reference = fit_static(without, P_offset=fit.P_offset, **LAB)
    assert fit.dropped == len(slack) == 12
    assert reference.dropped == 0
    assert fit.points["P"].size == reference.points["P"].size == held.size * 8
    for key in ("F0", "F1", "Km0", "Km1", "Kn0", "Kn1"):
        assert fit.coeffs[key] == pytest.approx(reference.coeffs[key], rel=1e-9), key
    # the offset is read at 0 bar, in the slack rows; without them "auto" finds no reading
    # near 0 and subtracts nothing
    assert fit.P_offset == pytest.approx(OFFSET_KPA * 1e3, rel=1e-12)
    assert fit_static(without, P_offset="auto", **LAB).P_offset == 0.0
    # the coefficient file's record keeps both
    record = fit.coeffs.provenance["fits"]["static"]
    assert (record["slack_dropped"], record["min_force_N"]) == (12, 0.0)
    assert record["P_offset_Pa"] == fit.P_offset


def test_slack_rows_kept_give_a_spring_that_pushes_and_a_warning():
    points = synthetic_static(TABLE1["C"], HELD)
    slack = {"P": np.repeat([20e3, 50e3], 8), "x": np.tile(np.linspace(0.0, 0.03, 8), 2),
             "F": np.zeros(16)}
    data = {k: np.concatenate([points[k], slack[k]]) for k in ("P", "x", "F")}
    with pytest.warns(UserWarning, match=r"the fitted spring stiffness K\(P\) is -\d+ N/m at "
                                         r"20 kPa, not positive.*slack points, kept by "
                                         r"min_force=None"):
        kept = fit_static(data, spring="one-range", min_force=None)
    assert kept.dropped == 0
    assert kept.points["P"].size == data["P"].size
    assert kept.coeffs["Km0"] < 0.0
    with pytest.warns(UserWarning, match=r"^16 of 72 points .* at 20 kPa \(8 of 8\), 50 kPa "
                                         r"\(8 of 8\); the first at mapping, row 56"):
        left_out = fit_static(data, spring="one-range")
    assert left_out.dropped == 16
    exact = fit_static(points, spring="one-range")
    assert left_out.coeffs["Km0"] == pytest.approx(exact.coeffs["Km0"], rel=1e-12)


def test_min_force_above_zero_and_too_few_points_left():
    points = synthetic_static(TABLE1["C"], np.arange(150e3, 451e3, 25e3))
    weak = points["F"] <= 10.0
    assert 0 < weak.sum() < points["F"].size
    with pytest.warns(UserWarning, match=rf"^{weak.sum()} of {weak.size} points have a force of "
                                         r"at most 10 N"):
        fit = fit_static(points, min_force=10.0)
    assert fit.dropped == weak.sum()
    assert fit.points["F"].min() > 10.0
    assert fit.coeffs["Km0"] == pytest.approx(TABLE1["C"]["Km0"], rel=1e-9)
    with (pytest.warns(UserWarning, match="points have a force of at most 1000 N"),
          pytest.raises(ValueError, match=r"^0 points pull with more than 1000 N \(104 slack "
                                          r"points left out\); the two-range fit needs at "
                                          r"least 6$")):
        fit_static(points, min_force=1000.0)
    # P_range first: only the slack points inside it are counted
    inside_range = points["P"] >= 175e3
    with pytest.warns(UserWarning, match=rf"^{(weak & inside_range).sum()} of "
                                         rf"{inside_range.sum()} points"):
        fit = fit_static(points, P_range=(175e3, 450e3), min_force=10.0)
    assert fit.dropped == (weak & inside_range).sum() < weak.sum()
    assert fit.points["P"].size == (~weak & inside_range).sum()


def test_a_pressure_offset_read_at_0_bar_is_removed_exactly(tmp_path):
    points = synthetic_static(TABLE1["C"], HELD)
    zero = [(0.0, x, 0.0) for x in np.linspace(0.0, 0.02, 5)]           # 0 bar, slack
    path = tmp_path / "offset.csv"
    _lab_file(path, points, zero)
    with pytest.warns(UserWarning, match="^5 of 61 points"):
        fit = fit_static(path, P_offset="auto", **LAB)
    assert fit.P_offset == pytest.approx(-1300.0, rel=1e-12)
    assert fit.dropped == 5
    for key in ("F0", "F1", "Km0", "Km1", "Kn0", "Kn1"):
        assert fit.coeffs[key] == pytest.approx(TABLE1["C"][key], rel=1e-9), key
    assert fit.coeffs.pressure_range == pytest.approx((150e3, 450e3), rel=1e-12)
    # a known offset [Pa] does the same; without one every pressure is 1.3 kPa low
    with pytest.warns(UserWarning, match="^5 of 61 points"):
        known = fit_static(path, P_offset=-1300.0, **LAB)
    assert known.coeffs["F0"] == pytest.approx(TABLE1["C"]["F0"], rel=1e-9)
    with (pytest.warns(UserWarning, match="^5 of 61 points"),
          pytest.warns(UserWarning, match=r"reads below 0 gauge at 5 points, the lowest "
                                          r"-1300 Pa \(line 4\)")):
        raw = fit_static(path, **LAB)
    assert raw.P_offset == 0.0
    # F = F0 + F1 P with P = P_read + 1.3 kPa: the offset moves into F0
    assert raw.coeffs["F0"] == pytest.approx(TABLE1["C"]["F0"] + TABLE1["C"]["F1"] * 1300.0,
                                             rel=1e-9)


def test_fit_static_takes_the_read_options():
    import inspect  # noqa: PLC0415

    from pmctl.identify.data import READ_OPTIONS  # noqa: PLC0415

    parameters = inspect.signature(fit_static).parameters
    assert all(parameters[name].default is None for name in READ_OPTIONS)
    assert parameters["min_force"].default == 0.0


def test_a_breakpoint_at_the_edge_of_the_data_is_reported():
    # Table 1's P* is 224.8 kPa; held pressures of 100-250 kPa put one level (250) above it
    points = synthetic_static(TABLE1["C"], np.arange(100e3, 251e3, 50e3))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = fit_static(points, min_force=None)
    messages = [str(w.message) for w in caught]
    # one level cannot give the upper line's slope: P* and Kn1 trade against each other
    assert any(re.match(r"the breakpoint P\* = .* kPa has 1 held pressure\(s\) above it "
                        r"\(of 4\)", m) for m in messages)
    assert any(re.match(r"the breakpoint P\* = .* kPa is not determined by these data", m)
               for m in messages)
    # what the data do determine, the lower line, is the model's, and P* stays inside them
    assert fit.coeffs["Km0"] == pytest.approx(TABLE1["C"]["Km0"], rel=1e-6)
    assert 200e3 <= spring_breakpoint(fit.coeffs) <= 250e3
    # with two or more levels on each side, no warning (the suite's filterwarnings=error)
    fit_static(synthetic_static(TABLE1["C"], np.arange(150e3, 301e3, 25e3)), min_force=None)
