"""The fair comparison: the committed gains, the command that makes them, the scoring tools."""

import json
import math
import shlex

import numpy as np
import pytest
from scipy.stats import binom

from pmctl.cli import main
from pmctl.paper.comparison import COMPARISON_FIGURES, best_designs
from pmctl.paper.report import ALL_FIGURES
from pmctl.studies.comparison.designs import DESIGNS, STUDY_SETTINGS, load_tuned_gains, tuned_entry
from pmctl.studies.comparison.study import (
    bootstrap,
    paired_ratio,
    score_design,
    score_study,
    stability_region,
)
from pmctl.studies.evaluation import evaluate, loop_poles, rig_loop
from pmctl.studies.scoring import PlantSet

ENTRIES = load_tuned_gains()
STUDY_KEYS = [f"{name}/{rig}" for name in DESIGNS for rig in ("ideal", "realistic")]
COMMITTED = "pmctl/studies/comparison/tuned_gains.json"


def test_the_file_has_every_design_on_both_rigs_and_the_check_case():
    assert set(STUDY_KEYS) | {"check"} == set(ENTRIES)


@pytest.mark.parametrize("key", STUDY_KEYS)
def test_each_entry_was_made_by_the_study_procedure_and_says_where_it_ended(key):
    entry = ENTRIES[key]
    name, rig = key.split("/")
    design = DESIGNS[name]
    assert entry["settings"] == STUDY_SETTINGS
    assert entry["command"].startswith(f"pmctl tune --controller {name} --rig {rig} ")
    assert entry["command"].endswith(f" --out {COMMITTED}")
    assert entry["feasible"]
    fixed = {k: v for k, v in design.space.items() if np.ndim(v) == 0}
    assert entry["params"] == {**fixed, **entry["gains"]}
    assert set(entry["gains"]) == set(design.space) - set(fixed)
    ends = []
    for k, value in entry["gains"].items():
        low, high = design.space[k]
        assert low <= value <= high
        where = math.log(value / low) / math.log(high / low)
        if not 0.01 <= where <= 0.99:
            ends.append(k)
    assert entry["at_bounds"] == ends
    # the stored pole is the loop's, recomputed; "on the cap" means within 2 % of it
    fastest = float(np.max(np.abs(loop_poles(design.controller, entry["params"], rig=rig))))
    assert entry["fastest_pole"] == pytest.approx(fastest, rel=1e-9)
    cap = STUDY_SETTINGS["constraints"]["max_pole"]
    assert fastest <= cap
    assert entry["on_pole_cap"] == (fastest > 0.98 * cap)
    assert entry["max_pressure_rate"] <= STUDY_SETTINGS["constraints"]["max_pressure_rate"]


@pytest.mark.slow
def test_the_check_command_reproduces_its_committed_entry(tmp_path):
    """Item 5's property: the same seed and settings give the committed gains again."""
    committed = ENTRIES["check"]
    words = shlex.split(committed["command"])
    assert words[:2] == ["pmctl", "tune"]
    assert words[-2:] == ["--out", COMMITTED]
    out = tmp_path / "gains.json"
    assert main([*words[1:-2], "--out", str(out)]) == 0
    again = json.loads(out.read_text())["entries"]["check"]
    assert again["gains"] == pytest.approx(committed["gains"], rel=1e-9)
    # what the simulations measure carries their rounding, which differs between machines
    # (1.3e-7 relative seen between two CPUs); the search's choice does not
    for key in ("score", "fastest_pole", "max_pressure_rate"):
        assert again[key] == pytest.approx(committed[key], rel=1e-6), key
    for key in ("params", "feasible", "at_bounds", "evaluations", "simulations", "message"):
        assert again[key] == committed[key], key
    # ADRC on its nominal plant has the poles (s + omega_c)^2 (s + omega_o)^3 (a triple
    # root, computed to about 1e-4 relative)
    gains = again["gains"]
    assert again["fastest_pole"] == pytest.approx(max(gains.values()), rel=1e-3)


def test_the_tune_command_rejects_bad_input_in_one_line(tmp_path, capsys):
    out = str(tmp_path / "x.json")
    assert main(["tune", "--controller", "pid", "--rig", "ideal", "--popsize", "0",
                 "--out", out]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["tune", "--controller", "pid", "--rig", "ideal", "--statistic", "p900",
                 "--out", out]) == 2
    assert "plant statistic must be" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["tune", "--controller", "lqr", "--rig", "ideal", "--out", out])
    with pytest.raises(ValueError, match="no tuned gains for 'pid/wet'"):
        tuned_entry("pid", "wet")


def test_bootstrap_interval_of_a_median_is_the_binomial_order_statistics():
    """With values 1..101 the resampled median is <= k exactly when at least 51 of the 101
    draws are <= k, a binomial event with p = k / 101: its 2.5 % and 97.5 % points are
    order statistics known in closed form."""
    values = np.arange(1.0, 102.0)
    est, low, high = bootstrap(values, resamples=20000, seed=3)
    cdf = [binom.sf(50, 101, k / 101) for k in range(1, 102)]        # P(median <= k)
    k_low = 1 + next(i for i, c in enumerate(cdf) if c >= 0.025)
    k_high = 1 + next(i for i, c in enumerate(cdf) if c >= 0.975)
    assert est == 51.0
    assert abs(low - k_low) <= 1
    assert abs(high - k_high) <= 1
    # a failed plant counts as worse than any: the 95th percentile is then infinite
    assert bootstrap(np.r_[values[:9], np.nan], "p95")[0] == math.inf


def test_paired_ratio_sees_through_the_plants_spread():
    rng = np.random.default_rng(0)
    b = rng.lognormal(0.0, 1.0, 200)                 # plants that differ by factors of e
    a = 0.8 * b * rng.normal(1.0, 0.01, 200)
    ratio, low, high = paired_ratio(a, b)
    assert 0.78 < low < ratio < high < 0.82
    # unpaired, the same numbers' medians overlap
    assert bootstrap(a)[2] > bootstrap(b)[1]


@pytest.mark.slow
def test_scoring_is_the_evaluation_of_the_tuned_gains_on_fresh_plants():
    scores = score_design("adrc", "realistic", n=3, T=1.0)
    entry = tuned_entry("adrc", "realistic")
    plants = PlantSet(n=3, seed=1)
    rig = {"valve_tau": 0.03, "Ts": 0.01, "resolution": 1e-5, "noise": 30e-6,
           "sensor_seed": 1000}
    again = evaluate(rig_loop("adrc", rig, plants), entry["params"], rig=rig, plants=plants,
                     objective={"T": 1.0})
    assert scores.rms_error == pytest.approx(again.error, rel=1e-12)
    assert scores.rms_pressure_rate == pytest.approx(again.rms_pressure_rate, rel=1e-12)
    assert scores.failures == [None] * 3


@pytest.mark.slow
def test_observer_beyond_its_forward_euler_limit_is_unstable():
    """The NDO's estimate, advanced by forward Euler, has the discrete pole 1 - c2 Ts / M: a
    sample period above 2 M / c2 makes it unstable whatever the rest of the loop does."""
    params = tuned_entry("pbcndo", "realistic")["params"]
    limit = 2 * 3.0 / params["ndo.c2"]
    region = stability_region("pbcndo", valve_taus=(0.03,), periods=(0.01, 1.5 * limit), T=2.0)
    assert 0.01 < limit
    assert region["stable"][:, 0].tolist() == [True, False]


@pytest.mark.slow
def test_figures_15_to_17_from_a_small_scoring():
    assert {15, 16, 17} <= set(ALL_FIGURES)
    results = {k: f(T=0.6, n=3) for k, f in COMPARISON_FIGURES.items()}
    assert len(results[15].rows) == 2 * 2 * len(DESIGNS)
    assert results[16].rows == []
    assert len(results[17].rows) == 2 * 25
    names = best_designs(score_study(3, 0.6))
    assert len(names) == 2
    assert {r["controller"] for r in results[17].rows} == {DESIGNS[n].label for n in names}
    for result in results.values():
        assert any("Fig. 1" in (ax.get_title() + result.figure.get_suptitle())
                   for ax in result.figure.axes)
