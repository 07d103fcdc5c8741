"""fit_pneumatics: the drive's C, b, V0 and tau from pressure records of the held muscle.

The truth of every check is independent of the fit: a closed form (the choked ramp behind a
first-order spool), or the parameters a synthetic record was integrated with through the
blocks' own right-hand sides (the spool as a state, a tighter DOP853), not the fit's model
(the spool's lag in closed form, LSODA, records stacked).
"""

import csv
import json
import math
import re
import warnings

import numpy as np
import pytest
from scipy import stats

from pmctl import muscle_chamber, proportional_valve
from pmctl.blocks.chamber import CHAMBER_DEFAULTS
from pmctl.blocks.proportional_valve import VALVE_DEFAULTS
from pmctl.cli import main
from pmctl.identify import (
    PNEUMATIC_FREE,
    FitWarning,
    fit_pneumatics,
    load_pneumatics,
    pneumatic_steps,
    read_pneumatic_record,
    synthetic_pneumatic_record,
)
from pmctl.model import P_ATM, R_AIR, RHO0, T0

#: The true drive: each coefficient 10-45 % away from the defaults the fit starts from.
TRUE_VALVE = {"C": 2.2e-8, "b": 0.35, "tau": 2.5e-3}
TRUE_CHAMBER = {"V0": 8.0e-5}
TRUTH = {**TRUE_VALVE, **TRUE_CHAMBER}
#: A calibrated 100 cm^3 tank on the second record separates C from V0.
TANK = 1e-4


def _records(openings=(1.0, 0.2), *, noise=None, seed=0, added=(0.0, TANK), x=(0.0, 0.0)):
    steps = pneumatic_steps(openings)
    return [synthetic_pneumatic_record(steps, valve=TRUE_VALVE, chamber=TRUE_CHAMBER, x=xi,
                                       added_volume=a, noise=noise, seed=seed + i)
            for i, (a, xi) in enumerate(zip(added, x, strict=True))]


def _fitted(fit):
    return {**{k: fit.valve[k] for k in TRUE_VALVE}, "V0": fit.chamber["V0"]}


def test_the_synthetic_record_is_the_choked_ramp_behind_a_first_order_spool():
    # from atmosphere, the command stepping from 0 to 1 at t1, the spool opens as
    # 1 - exp(-(t - t1) / tau) and the flow stays choked while (P + P_atm) / (P_supply +
    # P_atm) <= b: P = k (t - t1 - tau (1 - exp(-(t - t1) / tau))) with
    # k = n R T C rho0 (P_supply + P_atm) sqrt(T0 / T) / V (the drive's closed form); a spool
    # settled open from the start gives the ramp k t
    valve = {"C": 2.2e-8, "b": 0.35, "tau": 2.5e-3, "T_supply": 303.15}
    chamber = {"V0": 8.0e-5, "n": 1.3, "T": 303.15}
    P_supply = VALVE_DEFAULTS["P_supply"] + P_ATM
    k = 1.3 * R_AIR * 303.15 * 2.2e-8 * RHO0 * P_supply * math.sqrt(T0 / 303.15) / 8.0e-5
    t = np.arange(0.0, 0.02, 1e-4)
    t1 = t[1]
    stepped = synthetic_pneumatic_record((t, np.where(t >= t1, 1.0, 0.0)), valve=valve,
                                         chamber=chamber, x=0.0)["P_true"]
    settled = synthetic_pneumatic_record((t, np.ones_like(t)), valve=valve, chamber=chamber,
                                         x=0.0)["P_true"]
    lag = np.maximum(t - t1, 0.0)
    for P, closed in ((stepped, k * (lag - 2.5e-3 * (1.0 - np.exp(-lag / 2.5e-3)))),
                      (settled, k * t)):
        choked = ((P + P_ATM) / P_supply <= 0.35) & (t > t1)
        assert choked.sum() > 40
        np.testing.assert_allclose(P[choked], closed[choked], rtol=1e-9)


@pytest.fixture(scope="module")
def noise_free():
    """The default fit of two noise-free records: one plain, one with the tank."""
    records = _records()
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # a clean fit warns about nothing
        fit = fit_pneumatics(records, x=0.0, added_volume=[0.0, TANK])
    return records, fit


def test_noise_free_records_recover_C_b_V0_and_tau_with_default_options(noise_free):
    records, fit = noise_free
    assert fit.estimates.names == PNEUMATIC_FREE
    for key, value in _fitted(fit).items():
        assert value == pytest.approx(TRUTH[key], rel=1e-6), key
    # the fixed parameters stay the blocks' defaults; the fitted model is the record
    assert fit.chamber["V1"] == CHAMBER_DEFAULTS["V1"]
    assert fit.chamber["n"] == 1.2
    assert fit.valve["P_supply"] == VALVE_DEFAULTS["P_supply"]
    for rec, fitted, P0 in zip(records, fit.P_fitted, fit.initial_pressures, strict=True):
        assert np.max(np.abs(fitted - rec["P_true"])) < 0.1            # Pa, of 600 kPa
        assert abs(P0) < 0.01
    assert fit.ok
    assert fit.at_bounds == ()
    assert fit.residual_rms < 0.1


def test_the_fit_gives_blocks_params_and_a_file_that_round_trips(noise_free, tmp_path):
    _, fit = noise_free
    assert fit.valve_block().params["pvalve.b"] == fit.valve["b"]
    assert fit.chamber_block(name="c").params["c.V0"] == fit.chamber["V0"]
    assert fit.params["pvalve.tau"] == fit.valve["tau"]
    assert fit.params["chamber.V0"] == fit.chamber["V0"]
    path = tmp_path / "drive.json"
    fit.save(path)
    loaded = load_pneumatics(path)
    assert loaded["valve"] == dict(fit.valve)
    assert loaded["chamber"] == dict(fit.chamber)
    proportional_valve(**loaded["valve"])
    muscle_chamber(**loaded["chamber"])
    record = loaded["provenance"]["fits"]["pneumatic"]
    assert record["estimates"]["C"]["unit"] == "m^3/(s Pa)"
    assert record["free"] == list(PNEUMATIC_FREE)
    assert record["ok"] is True
    document = json.loads(path.read_text())
    assert document["chamber"]["V0"] == {"value": fit.chamber["V0"], "unit": "m^3"}
    path.write_text(json.dumps({**document, "version": 2}))
    with pytest.raises(ValueError, match="is not a pmctl drive file"):
        load_pneumatics(path)


@pytest.mark.slow
def test_two_held_lengths_separate_C_from_V0_without_a_tank():
    # the braid's volume grows by V1 x + V2 x^2 = 15.5 cm^3 at 40 mm
    records = _records(added=(0.0, 0.0), x=(0.0, 0.04))
    fit = fit_pneumatics(records, x=[0.0, 0.04])
    for key, value in _fitted(fit).items():
        assert value == pytest.approx(TRUTH[key], rel=1e-6), key
    assert 0.95 < fit.estimates.correlation[0, 2] < 0.99      # C with V0: close, below the limit


@pytest.mark.slow
def test_a_wrong_polytropic_exponent_scales_C_alone():
    # n multiplies the flow's effect on the pressure as C does (dP/dt = n R T m_dot / V at a
    # held length): records of n = 1.2 fitted with n = 1 give C 1.2 times the truth and V0,
    # b, tau unchanged, as exactly as the fit recovers them with the right n
    fit = fit_pneumatics(_records(), x=0.0, added_volume=[0.0, TANK], n=1.0)
    assert fit.chamber["n"] == 1.0
    expected = {**TRUTH, "C": 1.2 * TRUTH["C"]}
    for key, value in _fitted(fit).items():
        assert value == pytest.approx(expected[key], rel=1e-6), key
    assert fit.ok


def _noisy_fit(seed):
    """A fit of the two records with 1 kPa of white pressure noise: estimates and the fit."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "pressure column 'P' reads below 0 gauge")
        fit = fit_pneumatics(_records(noise={"P": 1e3}, seed=10 * seed), x=0.0,
                             added_volume=[0.0, TANK], rtol=1e-8)
    assert fit.ok
    assert fit.pressure_noise == pytest.approx((1e3, 1e3), rel=0.15)
    return fit.estimates, fit


def _distance(est, truth):
    """Mahalanobis distance of the truth from the estimate under the reported covariance."""
    error = est.values - truth
    return float(error @ np.linalg.solve(est.covariance, error))


def test_with_1_kPa_of_noise_the_estimate_is_within_its_reported_covariance():
    # under the fit's linearisation (estimate - truth) is normal with the reported covariance:
    # its Mahalanobis distance is chi^2 with 4 degrees of freedom (asserted inside its
    # 0.05 % and 99.95 % points) and each standardised error normal (asserted under 3.9,
    # p = 1e-4): false alarms under 0.15 %
    truth = np.array([TRUTH[k] for k in PNEUMATIC_FREE])
    est, fit = _noisy_fit(0)
    low, high = stats.chi2.ppf([0.0005, 0.9995], 4)
    assert low < _distance(est, truth) < high
    z = (est.values - truth) / np.sqrt(np.diag(est.covariance))
    assert np.all(np.abs(z) < 3.9), z
    # 1 kPa on some 1750 samples pins each coefficient to a few tenths of a per cent
    assert all(s / t < 3e-3 for s, t in zip(est.stderr.values(), truth, strict=True))
    assert 0.9 < fit.noise_ratio < 1.1


@pytest.mark.slow
def test_with_1_kPa_of_noise_the_95_percent_intervals_cover_the_truth():
    # Seeds are independent, so with calibrated intervals each coefficient's 95 % interval
    # misses the truth in Binomial(8, 0.05) of 8 seeds: 4 or more misses has probability
    # 3.7e-4 per coefficient; and the seeds' Mahalanobis distances add up to chi^2 with 32
    # degrees of freedom, asserted inside its 0.05 % and 99.95 % points. False alarms: 0.25 %.
    seeds, truth = 8, np.array([TRUTH[k] for k in PNEUMATIC_FREE])
    assert stats.binom.sf(3, seeds, 0.05) < 4e-4
    misses, distance = np.zeros(4, int), 0.0
    for seed in range(seeds):
        est, _ = _noisy_fit(seed)
        misses += [not low <= t <= high
                   for t, (low, high) in zip(truth, est.intervals.values(), strict=True)]
        distance += _distance(est, truth)
    assert np.all(misses <= 3), misses
    low, high = stats.chi2.ppf([0.0005, 0.9995], 4 * seeds)
    assert low < distance < high, distance


def test_records_at_one_volume_cannot_separate_C_from_V0():
    records = _records(added=(0.0, 0.0))
    with pytest.raises(ValueError, match=r"C and V0 cannot both be identified from records at "
                       r"one volume: the pressure depends on them only through C / V .* hold "
                       r"the muscle at two or more lengths"):
        fit_pneumatics(records, x=0.0)


def test_fills_that_stay_choked_cannot_identify_b():
    # 4 ms at full opening from atmosphere: 80 kPa, a ratio of 0.26 to the supply
    t = np.arange(0.0, 0.05, 1e-3)
    u = np.where((t >= 0.01) & (t < 0.014), 1.0, 0.0)
    records = [synthetic_pneumatic_record((t, u), valve=TRUE_VALVE, chamber=TRUE_CHAMBER,
                                          added_volume=a) for a in (0.0, TANK)]
    assert max(r["P"].max() for r in records) < 0.3 * (VALVE_DEFAULTS["P_supply"] + P_ATM) - P_ATM
    with pytest.raises(ValueError, match=r"b \(critical pressure ratio\) cannot be identified .* "
                       r"never exceeds 0.1.* record fills that run up to near the supply"):
        fit_pneumatics(records, x=0.0, added_volume=[0.0, TANK])


def test_tau_needs_a_step_and_every_coefficient_an_open_valve():
    t = np.arange(0.0, 0.1, 1e-3)
    opened = synthetic_pneumatic_record((t, np.full_like(t, 0.5)), x=0.0)
    with pytest.raises(ValueError, match=r"tau \(spool time constant\) cannot be identified: "
                       "the spool command never changes"):
        fit_pneumatics(opened, x=0.0, free=("C", "tau"))
    closed = {"t": t, "P": np.full_like(t, 2e5), "u": np.zeros_like(t)}
    with pytest.raises(ValueError, match=r"the spool command is 0 .* throughout every record"):
        fit_pneumatics(closed, x=0.0, free=("C",))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"free": ("C", "B0i")}, "free: unknown coefficient 'B0i'; give distinct coefficients "
                             "from C, b, V0, tau"),
    ({"free": ()}, "free: no coefficient"),
    ({"valve": {"Cv": 1.0}}, "valve has unknown parameter 'Cv'"),
    ({"valve": muscle_chamber()}, "valve must be a proportional_valve block or a mapping of its "
                                  "parameters"),
    ({"valve": {"b": 0.9995}}, "critical pressure ratio b must be < laminar pressure ratio"),
    ({"n": 1.5}, r"chamber.n \(polytropic exponent n\) must be >= 1 and <= 1.4"),
    ({"start": {"V1": 1.0}}, "start has 'V1', which is not free"),
    ({"added_volume": [0.0, -1e-5]}, re.escape("added_volume must be one value >= 0 m^3 or "
                                               "one per record (2)")),
    ({"x": [0.0, 0.01, 0.02]}, r"x \(the held contraction\) must be one value"),
])
def test_bad_options_are_named(kwargs, message):
    records = [{"t": [0.0, 1e-3, 2e-3, 3e-3], "P": [0.0, 1e3, 2e3, 3e3], "u": [0, 1, 1, 1]}] * 2
    with pytest.raises(ValueError, match=message):
        fit_pneumatics(records, **{"x": 0.0, **kwargs})


def _write(path, columns):
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows(zip(*columns.values(), strict=True))


def test_a_record_names_the_bad_line_of_its_file(tmp_path):
    path = tmp_path / "fill.csv"
    _write(path, {"t": [0.0, 0.001, 0.002], "P": [0.0, 20.0, 40.0], "u": [0, 100, 100],
                  "x": [5.0, 5.0, 5.0]})
    with pytest.raises(ValueError, match=rf"file {path}, line 3: spool command column 'u' must "
                       r"be a finite opening within -1 to 1 .* recorded in per cent\? pass "
                       r"units=\{'u': '%'\}"):
        read_pneumatic_record(path, units={"P": "kPa", "x": "mm"})
    record = read_pneumatic_record(path, units={"P": "kPa", "x": "mm", "u": "%"})
    assert record["u"].tolist() == [0.0, 1.0, 1.0]
    # a non-finite command in a mapping is named by its row and shown as written
    with pytest.raises(ValueError, match=r"^mapping, row 1: spool command column 'u' must be a "
                                         r"finite opening within -1 to 1 .* got nan$"):
        read_pneumatic_record({"t": [0.0, 0.001, 0.002], "P": [0.0, 2e4, 4e4],
                               "u": [0.0, np.nan, 1.0]}, x=0.0)
    assert record["x"] == pytest.approx(5e-3)
    _write(path, {"t": [0.0, 0.001, 0.002], "P": [0.0, 20.0, 40.0], "u": [0, 1, 1],
                  "x": [5.0, 5.2, 6.0]})
    with pytest.raises(ValueError, match=rf"contraction column 'x' must be held \(within 0.5 mm\)"
                       rf".* file {path}, line 4 is 6 mm against 5 mm"):
        read_pneumatic_record(path, units={"P": "kPa", "x": "mm"})
    _write(path, {"t": [0.0, 0.001, 0.002], "P": [0.0, 20.0, 40.0], "valve": [0, 1, 1]})
    with pytest.raises(ValueError, match=r"missing column 'u' \(spool command\) in the file .*"
                       r"its header \(line 1\) has 't', 'P', 'valve'"):
        read_pneumatic_record(path, x=0.0, units={"P": "kPa"})
    assert read_pneumatic_record(path, x=0.0, columns={"u": "valve"},
                                 units={"P": "kPa"})["u"].tolist() == [0, 1, 1]


def _warned(**kwargs):
    """``fit_pneumatics(**kwargs)`` and the warnings it gave: {message: category}."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit_pneumatics(**kwargs)
    return result, {str(w.message): w.category for w in caught}


@pytest.mark.slow
def test_a_wrong_supply_pressure_does_not_fit_and_says_so():
    fit, messages = _warned(records=_records((1.0,)), x=0.0, added_volume=[0.0, TANK],
                            valve={"P_supply": 500e3}, rtol=1e-8)
    assert not fit.ok
    assert fit.noise_ratio > 1e3
    assert any(m.startswith("the records reach 600 kPa, above the supply pressure P_supply = "
                            "500 kPa") for m in messages), messages
    assert [c for m, c in messages.items()
            if m.startswith("the drive's model does not fit the records")] == [FitWarning]


@pytest.mark.slow
def test_a_spool_lag_the_records_ask_below_zero_ends_at_its_bound():
    # C fixed 30 % low: the model fills too slowly and asks for a negative lag
    fit, messages = _warned(records=_records((1.0,)), x=0.0, added_volume=[0.0, TANK],
                            free=("tau",), valve={"C": 0.7 * TRUE_VALVE["C"], "b": 0.35},
                            chamber={"V0": TRUE_CHAMBER["V0"]}, rtol=1e-8)
    assert fit.valve["tau"] < 1e-12
    assert fit.at_bounds == ("spool time constant tau = 0 s",)
    assert [c for m, c in messages.items() if m.startswith(
        "spool time constant tau = 0 s: ended at its physical bound")] == [FitWarning]
    assert not fit.ok                                       # C is wrong, after all


def test_pneumatic_steps_fill_and_vent_at_each_opening_for_one_over_the_opening():
    steps = pneumatic_steps((1.0, 0.25), fill=0.05, vent=0.07, rest=0.01, dt=1e-3)
    levels, counts = np.unique(steps["u"], return_counts=True)
    assert dict(zip(levels.tolist(), counts.tolist(), strict=True)) == {
        -1.0: 70, -0.25: 280, 0.0: 10, 0.25: 200, 1.0: 50}
    order = steps["u"][np.r_[0, np.flatnonzero(np.diff(steps["u"])) + 1]]
    assert order.tolist() == [0.0, 1.0, -1.0, 0.25, -0.25]
    with pytest.raises(ValueError, match="openings must be spool openings 0 < a <= 1"):
        pneumatic_steps((1.5,))


def test_pneumatic_steps_last_as_long_as_the_nominal_drive_takes_to_fill():
    # by default the full-opening fill lasts 2.5 times P_supply over the initial choked ramp
    # n R T C rho0 (P_supply + P_atm) / V0 of the nominal drive (its blocks' defaults)
    C, V0 = VALVE_DEFAULTS["C"], CHAMBER_DEFAULTS["V0"]
    P_supply = VALVE_DEFAULTS["P_supply"]
    ramp = P_supply * V0 / (1.2 * R_AIR * T0 * C * RHO0 * (P_supply + P_ATM))
    for valve, scale in ((None, 1.0), (proportional_valve(C=2.0 * C), 0.5)):
        steps = pneumatic_steps((1.0,), valve=valve, dt=1e-5)
        assert np.sum(steps["u"] == 1.0) == round(2.5 * scale * ramp / 1e-5)
        assert np.sum(steps["u"] == -1.0) == round(3.5 * scale * ramp / 1e-5)


# -- the command line ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def rig_files(tmp_path_factory):
    """Two noise-free records as a lab writes them: ms, kPa, mm, the command in per cent."""
    folder = tmp_path_factory.mktemp("drive")
    for name, added in {"plain.csv": 0.0, "tank.csv": TANK}.items():
        rec = synthetic_pneumatic_record(pneumatic_steps((1.0,)), valve=TRUE_VALVE,
                                         chamber=TRUE_CHAMBER, x=0.0, added_volume=added)
        _write(folder / name, {"t": rec["t"] * 1e3, "P": rec["P"] / 1e3, "u": rec["u"] * 100,
                               "x": rec["x"] * 1e3})
    return folder


def _identify(capsys, *args):
    code = main(["identify", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


UNITS = "t=ms,P=kPa,u=%,x=mm"


def test_the_command_line_fits_the_drive_from_csv_files(rig_files, tmp_path, capsys):
    out = tmp_path / "drive.json"
    code, stdout, err = _identify(capsys, "--pneumatic", rig_files / "plain.csv",
                                  rig_files / "tank.csv", "--units", UNITS, "--added-volume",
                                  "0", "100cm3", "--out", out)
    assert code == 0, err
    assert stdout.startswith("pneumatic fit (2 records, free C, b, V0, tau; supply 600 kPa, "
                             "n = 1.2)")
    assert "times the pressure noise: fits" in stdout
    assert "warning" not in stdout
    loaded = load_pneumatics(out)
    for key, value in TRUE_VALVE.items():
        assert loaded["valve"][key] == pytest.approx(value, rel=1e-6), key
    assert loaded["chamber"]["V0"] == pytest.approx(TRUE_CHAMBER["V0"], rel=1e-6)


@pytest.mark.parametrize(("args", "message"), [
    (["--static", "{plain}"], "--static applies to the muscle's fit, not to --pneumatic"),
    (["--mass", "3"], "--mass applies to the muscle's fit"),
    (["--units", "F=N"], "--units: unknown quantity 'F'; quantities are t, P, u, x"),
    (["--units", "u=V"], "--units: the unit of spool command u must be one of 1, %, got 'V'"),
    (["--free", "C,tau,B0i"], "--free: unknown coefficient 'B0i'; give distinct coefficients "
                              "of the drive from C, b, V0, tau"),
    (["--contraction", "0", "1", "2"], "--contraction takes one value or one per --pneumatic "
                                       "file (2), got 3"),
    (["--contraction", "4inch"], "--contraction: '4inch' is not a contraction; give a number, "
                                 "in the pressure files' unit (mm) or followed by one of m"),
    (["--added-volume=-1cm3"], "--added-volume must be volumes >= 0, got -1cm3"),
    (["--added-volume", "1gal"], "--added-volume: '1gal' is not a volume"),
    (["--supply", "6atm"], "--supply: '6atm' is not a pressure"),
    (["--supply", "0"], "--supply: pvalve.P_supply (supply gauge pressure P_supply) must be "
                        "> 0 Pa"),
    (["--n", "1.6"], "--n: chamber.n (polytropic exponent n) must be >= 1 and <= 1.4"),
    (["--columns", "u=valve"], "missing column 'valve' (spool command) in the file"),
    ([], "C and V0 cannot both be identified from records at one volume"),
])
def test_bad_pneumatic_arguments_are_one_line_exit_2_before_anything_is_written(
        rig_files, tmp_path, capsys, args, message):
    out = tmp_path / "drive.json"
    code, stdout, err = _identify(capsys, "--pneumatic", rig_files / "plain.csv",
                                  rig_files / "tank.csv", "--units", UNITS,
                                  *[a.format(plain=rig_files / "plain.csv") for a in args],
                                  "--out", out)
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert message in lines[0]
    assert not out.exists()
    if not message.startswith("C and V0"):
        assert stdout == ""                         # refused before any fit


@pytest.mark.parametrize(("args", "message"), [
    (["--out", "{out}"], "give --static (the muscle's static test) or --pneumatic"),
    (["--supply", "6bar", "--out", "{out}"], "--supply needs --pneumatic"),
])
def test_the_muscle_fit_needs_static_and_refuses_the_drive_options(tmp_path, capsys, args,
                                                                   message):
    out = tmp_path / "x.json"
    code, _, err = _identify(capsys, *[a.format(out=out) for a in args])
    assert code == 2
    assert message in err
    assert len(err.splitlines()) == 1
    assert not out.exists()
