"""The tuner's logic without a browser: settings, sliders, runs, the runner, the export."""

import contextlib
import errno
import io
import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
import zipfile

import pytest

import pmctl
from pmctl.app import (
    Runner,
    TunerRun,
    TunerSettings,
    build_loop,
    gain_sliders,
    make_page,
    python_snippet,
    run_settings,
    slider_range,
)
from pmctl.app.runs import format_metric
from pmctl.app.settings import valve_conductance
from pmctl.blocks import loops
from pmctl.blocks._block import Bound
from pmctl.blocks.loops import paper_loop
from pmctl.model.pneumatics import P_ATM, chamber_volume, sonic_conductance
from pmctl.sim.sampled import position_sensor, simulate_sampled

# --- sliders ------------------------------------------------------------------------


@pytest.mark.parametrize(("bound", "default", "expected"), [
    (Bound("gain", "N s/m", lower=0.0), 50.0, (0.5, 5000.0, True)),        # default / 100 .. x 100
    (Bound("gain", "N/m", lower=10.0), 50.0, (10.0, 5000.0, True)),         # clipped below
    (Bound("gain", "", lower=0.0, upper=1000.0), 50.0, (0.0, 1000.0, False)),  # bound's range
    (Bound("gain", "", lower=1.0, upper=1e4), 50.0, (1.0, 1e4, True)),      # four decades
    (Bound("gain", "", lower=1.0, upper=50.0), 5.0, (1.0, 50.0, False)),    # under two decades
    (Bound("gain", "", upper=200.0), 50.0, (0.5, 200.0, True)),             # clipped above
    (Bound("gain", "s", lower=0.0), 0.0, (0.0, 1.0, False)),                # no scale: one unit
])
def test_slider_range(bound, default, expected):
    assert slider_range(bound, default) == pytest.approx(expected)


@pytest.mark.parametrize("controller", loops.CONTROLLERS)
def test_sliders_are_the_gains_each_block_declares(controller):
    blocks = [b for b in loops.controller_blocks(controller, "C", M=3.0) if b is not None]
    expected = [(b.pmctl_block.key(g), b.pmctl_block.bounds[g].unit, b.params[b.pmctl_block.key(g)])
                for b in blocks for g in b.pmctl_block.gains]
    sliders = gain_sliders(controller, "C", M=3.0)
    assert [(s.key, s.unit, s.value) for s in sliders] == expected
    for s in sliders:
        assert s.start <= s.value <= s.end
        assert s.log == (s.start > 0 and s.end / s.start >= 100)
        assert s.label.startswith(s.key.rpartition(".")[2])


def test_pbc_gain_slider_values():
    eta = gain_sliders("pbc")[0]
    assert (eta.key, eta.unit, eta.value, eta.start, eta.end, eta.log) == (
        "pbc.eta_gain", "N s/m", 50.0, 0.5, 5000.0, True)
    assert eta.label == "eta_gain [N s/m]"


@pytest.fixture
def extra_controller(monkeypatch):
    """A controller registered as another branch would: a slow PID with an upper-bounded gain."""
    def build(coeffs, M, g):
        block = pmctl.pid_controller(kp=2e6, ki=0.0, kd=0.0, coeffs=coeffs, M=M, g=g)
        return block, None
    monkeypatch.setitem(loops._BUILDERS, "slowpid", build)
    monkeypatch.setattr(loops, "CONTROLLERS", (*loops.CONTROLLERS, "slowpid"))
    return "slowpid"


def test_a_controller_added_to_the_registry_gets_sliders_and_runs(extra_controller):
    sliders = gain_sliders(extra_controller)
    assert [s.key for s in sliders] == ["pid.kp", "pid.ki", "pid.kd"]
    assert sliders[0].value == 2e6
    run = run_settings(TunerSettings(controller=extra_controller, T=1.0,
                                     gains={"pid.kp": 4e6}))
    assert run.ok, run.error
    by_hand = pmctl.simulate(pmctl.closed_loop(
        pmctl.pid_controller(kp=4e6, ki=0.0, kd=0.0), plant=pmctl.muscle_plant("C2"),
        disturbance=pmctl.friction(10.0)), T=1.0)
    assert run.metrics["rms_error"] == pmctl.metrics(by_hand)["rms_error"]


# --- runs ---------------------------------------------------------------------------


def test_run_equals_the_papers_loop_simulated_by_hand():
    run = run_settings(TunerSettings(controller="pbcndo", plant="C2", mass=3.0,
                                     gains={"pbc.eta_gain": 500.0}))
    assert run.ok, run.error
    expected = pmctl.metrics(pmctl.simulate(paper_loop("pbcndo", "C2", eta_gain=500.0)))
    assert run.metrics == pytest.approx(expected, rel=1e-12)
    assert format_metric("rms_error", run.metrics["rms_error"]) == \
        f"{1e3 * expected['rms_error']:.4g}"
    assert run.pressure_limits == (0.0, 600e3)
    assert run.band == (150e3, 420e3)


def test_sampled_run_equals_simulate_sampled_by_hand():
    settings = TunerSettings(controller="pid", Ts=0.01, sensor_resolution=1e-5,
                             sensor_noise=3e-5, T=1.0)
    run = run_settings(settings)
    assert run.ok, run.error
    loop = pmctl.closed_loop(pmctl.pid_controller(), plant=pmctl.muscle_plant("C2"),
                             disturbance=pmctl.friction(10.0))
    resp = simulate_sampled(loop, T=1.0, Ts=0.01, sensor=position_sensor(1e-5, 3e-5),
                            rtol=1e-8, atol=1e-10)
    assert run.metrics == pytest.approx(pmctl.metrics(resp), rel=1e-12)
    assert run.resp.time.size == 101


def test_loop_has_the_chosen_parts():
    loop = build_loop(TunerSettings(controller="pbc", friction="lugre", valve_tau=0.02,
                                    offset=0.03, amplitude=0.01, mass=4.0))
    assert sorted(loop.state_labels) == ["friction_z", "plant_v", "plant_x", "valve_P"]
    assert loop.params["valve.tau"] == 0.02
    assert loop.params["friction.static"] == 15.0
    assert loop.params["reference.offset"] == 0.03
    assert loop.params["plant.M"] == loop.params["pbc.M"] == 4.0
    assert "d_hat" not in loop.output_labels


@pytest.mark.parametrize(("settings", "words"), [
    (TunerSettings(offset=0.1), "H1"),                   # muscle beyond the law's range
    (TunerSettings(friction="lugre", coulomb=0.0), "coulomb"),
    (TunerSettings(mass=-1.0), "M"),
    (TunerSettings(gains={"pbc.eta_gain": -5.0}), "eta_gain"),
    (TunerSettings(gains={"pid.kp": 1.0}), "unknown parameter 'pid.kp'"),
    (TunerSettings(plant="/no/such/file.json"), "no such file"),
])
def test_a_failed_run_is_a_message(settings, words):
    run = run_settings(settings)
    assert not run.ok
    assert run.resp is None
    assert words in run.error


@pytest.mark.parametrize(("changes", "words"), [
    ({"controller": "lqr"}, "controller must be one of"),
    ({"friction": "dahl"}, "friction model must be one of"),
    ({"T": 0.0}, "T must be a finite number > 0 s"),
    ({"Ts": -0.01}, "Ts must be a finite number >= 0 s"),
    ({"sensor_noise": 1e-5}, "needs a sample period"),
])
def test_bad_settings_name_the_quantity(changes, words):
    with pytest.raises(ValueError, match=words):
        TunerSettings(**changes).check()


# --- export -------------------------------------------------------------------------


def _exec_snippet(settings):
    namespace, out = {}, io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(python_snippet(settings), namespace)
    return namespace, out.getvalue()


@pytest.fixture
def muscle_file(tmp_path):
    return str(pmctl.save_coefficients("C1", tmp_path / "muscle.json",
                                       pressure_range=(160e3, 400e3)))


@pytest.mark.parametrize("case", ["default", "valve_stribeck", "lugre_pid", "file", "sampled",
                                  "drive", "drive_sampled"])
def test_exported_snippet_reproduces_the_run(case, muscle_file):
    settings = {
        "default": TunerSettings(T=2.0),
        "valve_stribeck": TunerSettings(controller="pbc", valve_tau=0.03, friction="stribeck",
                                        coulomb=5.0, viscous=20.0, T=2.0,
                                        gains={"pbc.eta_gain": 321.0, "pbc.slope": 2.5}),
        "lugre_pid": TunerSettings(controller="pid", friction="lugre", mass=2.0, T=2.0,
                                   gains={"pid.kp": 2.5e7}),
        "file": TunerSettings(plant=muscle_file, model=muscle_file, T=2.0),
        "sampled": TunerSettings(Ts=0.005, sensor_noise=1e-5, T=0.5),
        "drive": TunerSettings(controller="smc", drive=True, drive_flow=300 / 60000,
                               drive_supply=500e3, drive_V0=1.5e-4, drive_kp=150.0, T=1.0),
        "drive_sampled": TunerSettings(drive=True, Ts=0.005, drive_Ts=0.001, drive_ki=5e3,
                                       T=0.3),
    }[case]
    run = run_settings(settings)
    assert run.ok, run.error
    namespace, printed = _exec_snippet(settings)
    assert pmctl.metrics(namespace["resp"]) == run.metrics      # the same numbers, exactly
    # in the page's units and digits: mm and kPa with 4 significant digits, a line a metric
    assert f"RMS error: {1e3 * run.metrics['rms_error']:.4g} mm\n" in printed
    assert f"peak pressure: {1e-3 * run.metrics['peak_pressure']:.4g} kPa\n" in printed
    assert printed.count("\n") == len(run.metrics)
    assert namespace["params"] == settings.gains
    if case == "file":
        assert run.band == (160e3, 400e3)
        assert "pmctl.load_coefficients(" in python_snippet(settings)


# --- the pneumatic drive -----------------------------------------------------------

#: The drive's default valve as its docs cite it: a 700 l/min nominal flow (6 to 5 bar).
DATASHEET_FLOW = 700 / 60000


def test_drive_defaults_are_the_blocks_defaults():
    s = TunerSettings()
    assert s.drive is False
    pctl, valve, chamber = (pmctl.pressure_controller().params, pmctl.proportional_valve().params,
                            pmctl.muscle_chamber().params)
    assert (s.drive_kp, s.drive_ki) == (pctl["pctl.kp"], pctl["pctl.ki"])
    assert s.drive_supply == valve["pvalve.P_supply"]
    assert s.drive_flow == DATASHEET_FLOW
    assert s.drive_V0 == chamber["chamber.V0"]
    built = build_loop(TunerSettings(drive=True)).params
    by_hand = pmctl.closed_loop("pbcndo", plant=pmctl.muscle_plant("C2"),
                                disturbance=pmctl.friction(10.0),
                                pneumatics=pmctl.pneumatic_drive()).params
    drive_keys = [k for k in by_hand if k.split(".")[0] in ("pctl", "pvalve", "chamber")]
    assert len(drive_keys) > 10
    assert {k: built[k] for k in drive_keys} == {k: by_hand[k] for k in drive_keys}


def test_valve_size_is_the_nominal_flow():
    # ISO 6358 at fixed pressures: the conductance is proportional to the flow it passes
    C = pmctl.proportional_valve().params["pvalve.C"]
    for litres in (1.0, 70.0, 350.0, 2000.0):
        assert valve_conductance(litres / 60000) == pytest.approx(C * litres / 700, rel=1e-14)


def _drive_by_hand(s):
    """The loop of ``s`` built from the default drive, its values given as run-time parameters.

    The conductance is ISO 6358's for the nominal flow from 6 to 5 bar gauge (computed as
    :func:`pmctl.proportional_valve` documents it: a one-ulp change of C moves a run's RMS
    error by about 1e-6 relative, so it must be the same number), and the controller's
    nominal volume is the chamber's at 25 mm.
    """
    default = pmctl.pneumatic_drive().params
    C = float(sonic_conductance(s.drive_flow, default["pvalve.b"], 600e3 + P_ATM,
                                500e3 + P_ATM))
    V = float(chamber_volume(0.025, s.drive_V0, default["chamber.V1"], default["chamber.V2"]))
    controller, observer = loops.controller_blocks(s.controller, s.model, M=s.mass)
    loop = pmctl.closed_loop(controller, observer=observer,
                             plant=pmctl.muscle_plant(s.plant, M=s.mass),
                             disturbance=pmctl.friction(s.coulomb, s.viscous),
                             pneumatics=pmctl.pneumatic_drive())
    params = {"pvalve.C": C, "pctl.C": C, "pvalve.P_supply": s.drive_supply,
              "pctl.P_supply": s.drive_supply, "chamber.V0": s.drive_V0, "pctl.V": V,
              "pctl.kp": s.drive_kp, "pctl.ki": s.drive_ki, **s.gains}
    return loop, params


def test_run_through_the_drive_equals_simulate_by_hand():
    s = TunerSettings(drive=True, drive_flow=400 / 60000, drive_supply=550e3, drive_V0=1.2e-4,
                      drive_kp=150.0, drive_ki=8e3, T=1.0, gains={"pbc.eta_gain": 200.0})
    run = run_settings(s)
    assert run.ok, run.error
    loop, params = _drive_by_hand(s)
    resp = pmctl.simulate(loop, T=1.0, params=params)
    assert run.metrics == pytest.approx(pmctl.metrics(resp), rel=1e-12)
    for name in ("P", "P_cmd", "u"):
        assert pmctl.signal(run.resp, name) == pytest.approx(pmctl.signal(resp, name),
                                                             rel=1e-12, abs=1e-12 * 600e3)
    assert run.pressure_limits == (0.0, 600e3)     # the outer controller's


def test_sampled_run_through_the_drive_equals_simulate_sampled_by_hand():
    s = TunerSettings(controller="pid", drive=True, drive_V0=2e-4, Ts=0.005, drive_Ts=0.001,
                      T=0.3)
    run = run_settings(s)
    assert run.ok, run.error
    loop, params = _drive_by_hand(s)
    resp = simulate_sampled(loop, T=0.3, Ts=0.005, Ts_inner=0.001, params=params,
                            rtol=1e-8, atol=1e-10)
    assert run.metrics == pytest.approx(pmctl.metrics(resp), rel=1e-12)
    assert run.resp.time.size == 61


def test_a_valve_too_small_to_follow_warns():
    # 1 l/min, 1/700 of the default: the spool stays fully open most of the run
    run = run_settings(TunerSettings(drive=True, drive_flow=1 / 60000, T=1.0))
    assert run.ok, run.error
    assert any("spool command" in w and "saturated at +/-1" in w for w in run.warnings)
    sampled = run_settings(TunerSettings(drive=True, drive_flow=1 / 60000, Ts=0.005, T=0.3))
    assert sampled.ok, sampled.error
    assert any("spool command" in w and "saturated at +/-1" in w for w in sampled.warnings)
    default = run_settings(TunerSettings(drive=True, T=1.0))
    assert not any("spool" in w for w in default.warnings)


@pytest.mark.parametrize(("changes", "words"), [
    ({"valve_tau": 0.03}, "set valve_tau to 0 s to use the drive"),
    ({"drive_flow": 0.0}, r"drive_flow \(the drive's valve nominal flow\) must be a finite "
                          r"number > 0 m\^3/s"),
    ({"drive_supply": -1.0}, "drive_supply .* > 0 Pa"),
    ({"drive_V0": math.nan}, "drive_V0 .* > 0 m\\^3"),
    ({"drive_kp": -1.0}, "drive_kp .* >= 0 1/s"),
    ({"drive_Ts": 1e-3}, "needs the pneumatic drive and a sample period Ts > 0 s"),
])
def test_bad_drive_settings_name_the_quantity(changes, words):
    with pytest.raises(ValueError, match=words):
        TunerSettings(drive=True, **changes).check()
    run = run_settings(TunerSettings(drive=True, **changes))     # the page shows the message
    assert not run.ok
    assert next(iter(changes)) in run.error


def test_json_round_trip(muscle_file):
    settings = TunerSettings(controller="pbc", plant=muscle_file, valve_tau=0.01, Ts=0.002,
                             sensor_noise=2e-5, gains={"pbc.eta_gain": 123.0})
    text = settings.to_json()
    assert json.loads(text)["settings"]["gains"] == {"pbc.eta_gain": 123.0}
    assert TunerSettings.from_json(text) == settings


def test_drive_settings_round_trip_and_old_documents_load():
    settings = TunerSettings(drive=True, drive_supply=450e3, drive_flow=0.01, drive_V0=1e-4,
                             drive_kp=300.0, drive_ki=2e4, Ts=0.002, drive_Ts=5e-4)
    document = json.loads(settings.to_json())
    assert document["settings"]["drive"] is True
    assert TunerSettings.from_json(settings.to_json()) == settings
    # a document written before the drive existed: every drive setting at its default
    old = {"controller": "pid", "plant": "C2", "model": "C", "mass": 2.0,
           "friction": "coulomb", "coulomb": 10.0, "viscous": 0.0, "offset": 0.023,
           "amplitude": 0.015, "valve_tau": 0.02, "Ts": 0.0, "sensor_resolution": 0.0,
           "sensor_noise": 0.0, "T": 10.0, "gains": {"pid.kp": 1e7}}
    loaded = TunerSettings.from_json(json.dumps({"format": "pmctl.tuner", "version": 1,
                                                 "settings": old}))
    assert loaded == TunerSettings(**old)
    assert loaded.drive is False
    assert loaded.drive_flow == DATASHEET_FLOW


@pytest.mark.parametrize(("text", "words"), [
    ("{", "not valid JSON"),
    ('{"format": "pmctl.coefficients", "version": 1}', "expected format 'pmctl.tuner'"),
    ('{"format": "pmctl.tuner", "version": 1, "settings": {"gain": 1}}', "unknown setting"),
])
def test_bad_json(text, words):
    with pytest.raises(ValueError, match=words):
        TunerSettings.from_json(text)


# --- runner -------------------------------------------------------------------------


def test_runner_runs_the_first_and_the_latest_of_a_burst():
    ran, delivered = [], []
    started, release = threading.Event(), threading.Event()

    def fake(settings):
        ran.append(settings.mass)
        started.set()
        release.wait(30)
        return TunerRun(settings)

    runner = Runner(delivered.append, debounce=2.0, run=fake)
    runner.request(TunerSettings(mass=1.0))      # after a pause: runs at once, not in 2 s
    assert started.wait(1.5)
    for mass in (2.0, 3.0, 4.0):                # the rest of the burst: only the last runs
        runner.request(TunerSettings(mass=mass))
    release.set()
    assert runner.wait(timeout=30)
    assert ran == [1.0, 4.0]
    assert [r.number for r in delivered] == [1, 4]
    runner.close()


def test_a_burst_waits_for_a_pause():
    ran = []

    def fake(settings):
        ran.append((settings.mass, time.monotonic()))
        return TunerRun(settings)

    runner = Runner(lambda run: None, debounce=0.5, run=fake)
    runner.request(TunerSettings(mass=1.0))
    assert runner.wait(timeout=30)
    first = time.monotonic()
    runner.request(TunerSettings(mass=2.0))      # within 0.5 s of the first: a burst
    asked = time.monotonic()
    assert runner.wait(timeout=30)
    if asked - first < 0.4:                       # (a slow machine may end the burst)
        assert ran[1][1] - asked >= 0.45
    assert [m for m, _ in ran] == [1.0, 2.0]
    runner.close()


def test_requests_during_a_run_collapse_into_one():
    started, release, ran = threading.Event(), threading.Event(), []

    def slow(settings):
        ran.append(settings.mass)
        started.set()
        release.wait(30)
        return TunerRun(settings)

    delivered = []
    runner = Runner(delivered.append, debounce=0.0, run=slow)
    runner.request(TunerSettings(mass=1.0))
    assert started.wait(30)
    for mass in (2.0, 3.0, 5.0):        # while the first run goes on
        runner.request(TunerSettings(mass=mass))
    assert not runner.idle
    release.set()
    assert runner.wait(timeout=30)
    assert ran == [1.0, 5.0]
    assert [r.number for r in delivered] == [1, 4]
    runner.close()


def test_runner_survives_a_crashing_run_and_a_crashing_page():
    def crash(settings):
        raise RuntimeError("boom")

    delivered = []
    runner = Runner(delivered.append, debounce=0.0, run=crash)
    runner.request(TunerSettings())
    assert runner.wait(timeout=30)
    assert delivered[0].error == "unexpected RuntimeError: boom"

    def bad_page(run):
        raise KeyError("page")

    runner = Runner(bad_page, debounce=0.0, run=TunerRun)
    with contextlib.redirect_stderr(io.StringIO()):
        runner.request(TunerSettings())
        assert runner.wait(timeout=30)
        runner.request(TunerSettings())
        assert runner.wait(timeout=30)
    assert runner.done == 2
    runner.close()


def test_debounce_must_be_a_time():
    with pytest.raises(ValueError, match="debounce must be a finite number >= 0 s"):
        Runner(print, debounce=-1.0)


# --- the page without a browser -----------------------------------------------------


def _settled(page, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if page.runner.idle and page.runner.done == page.runner.latest:
            return True
        time.sleep(0.02)
    return False


def test_page_shows_the_run_of_its_controls(extra_controller):
    TunerPage = pytest.importorskip("pmctl.app.page").TunerPage

    page = TunerPage(TunerSettings(T=2.0), debounce=0.0)
    assert _settled(page)
    assert "slowpid" in page.w["controller"].options
    expected = run_settings(TunerSettings(T=2.0, gains=page.gains))
    assert page.last_good.metrics == expected.metrics
    assert f"<td class='current' style='text-align:right'>" \
           f"{format_metric('rms_error', expected.metrics['rms_error'])}</td>" in \
           page.table.object

    page._pin()
    page.w["controller"].value = "slowpid"          # new gain sliders, a new run
    assert _settled(page)
    assert list(page.gains) == ["pid.kp", "pid.ki", "pid.kd"]
    assert page.last_good.settings.controller == "slowpid"
    assert page.baseline.settings.controller == "pbcndo"

    good = page.last_good
    page.f["offset"].input.value = 100.0           # x_ref(0) = 85 mm: H1 < 0
    assert _settled(page)
    assert page.last_good is good
    assert "H1" in page.error.object
    assert "data-state='failed'" in page.status.object
    page.runner.close()


def test_page_switches_the_drive_on_and_shows_its_warning():
    TunerPage = pytest.importorskip("pmctl.app.page").TunerPage

    page = TunerPage(TunerSettings(T=1.0, valve_tau=0.02), debounce=0.0)
    assert _settled(page)
    assert not page.drive_box.visible
    assert not page.plots.u_figure.visible
    assert not page.f["valve_tau"].disabled
    page.w["drive"].value = True
    assert _settled(page)
    assert page.f["valve_tau"].disabled
    assert page.drive_box.visible
    assert page.settings.drive
    assert page.settings.valve_tau == 0.0
    assert page.last_good.settings == page.settings
    assert page.last_good.metrics == run_settings(page.settings).metrics
    assert page.plots.u_figure.visible
    assert page.plots.p_cmd.visible
    assert page.plots.source.data["P"] == pytest.approx(
        1e-3 * pmctl.signal(page.last_good.resp, "P"))
    assert page.settings.drive_flow == DATASHEET_FLOW      # the field shows 700 l/min
    assert page.w["drive_flow"].value == pytest.approx(700.0)
    assert "pneumatics=drive" in page.snippet.object

    page.w["drive_flow"].value = 1.0                       # l/min
    assert _settled(page)
    assert page.settings.drive_flow == pytest.approx(1 / 60000, rel=1e-15)
    assert "id='pmctl-warnings'" in page.notes.object
    assert "spool command" in page.notes.object

    page.w["drive_V0"].value = 0.0                         # cm^3: refused, with the bound
    assert _settled(page)
    assert "drive_V0" in page.error.object
    assert "&gt; 0 m^3" in page.error.object
    page.runner.close()


def test_a_coefficient_file_is_offered_and_chosen(muscle_file):
    pytest.importorskip("panel")
    page = make_page(TunerSettings(T=1.0), coeffs=muscle_file)
    assert _settled(page)
    assert page.w["plant"].options["file muscle.json"] == muscle_file
    assert page.w["plant"].value == page.w["model"].value == muscle_file
    assert page.last_good.band == (160e3, 400e3)
    assert page.last_good.metrics == run_settings(TunerSettings(
        T=1.0, plant=muscle_file, model=muscle_file, gains=page.gains)).metrics
    page.runner.close()


def test_cli_rejects_a_missing_coefficient_file(tmp_path):
    result = subprocess.run([sys.executable, "-m", "pmctl", "app", "--coeffs",
                             str(tmp_path / "none.json")], capture_output=True, text=True,
                            timeout=120, check=False)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1
    assert "none.json" in result.stderr
    assert result.stdout == ""


def test_cli_rejects_a_bad_port():
    pytest.importorskip("panel")
    result = subprocess.run([sys.executable, "-m", "pmctl", "app", "--port", "70000"],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2
    assert result.stderr == "pmctl: error: port must be an integer from 1 to 65535, " \
                            "got 70000\n"


def test_cli_reports_a_port_in_use():
    pytest.importorskip("panel")
    with socket.socket() as taken:
        taken.bind(("localhost", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run([sys.executable, "-m", "pmctl", "app", "--port", str(port)],
                                capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2
    assert result.stderr.startswith(f"pmctl: error: [Errno {errno.EADDRINUSE}] port {port} on "
                                    "localhost is already in use")
    assert f"--port {port + 1}" in result.stderr         # a way out
    assert result.stderr.count("\n") == 1
    assert "the tuner is at" not in result.stdout


@pytest.mark.slow
def test_tuner_displays_inline_in_a_notebook():
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("panel")
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("from pmctl.app import TunerSettings, tuner\n"
                                  "view = tuner(TunerSettings(T=1.0))\nview"),
        nbformat.v4.new_code_cell("import asyncio\nassert view.runner.wait(120)\n"
                                  "await asyncio.sleep(0.5)   # the kernel's loop draws it\n"
                                  "print(view.last_good.metrics['rms_error'])"),
    ]
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3").execute()
    outputs = nb.cells[0].outputs
    kinds = {key for out in outputs for key in out.get("data", {})}
    assert "application/vnd.holoviews_exec.v0+json" in kinds
    rms = float(nb.cells[1].outputs[0]["text"])
    expected = run_settings(TunerSettings(T=1.0)).metrics["rms_error"]
    assert rms == pytest.approx(expected, rel=1e-12)


# --- failures: their cause and a way out --------------------------------------------

#: The issue's diverging sampled run: a light mass, a fast observer, a slow sample period.
DIVERGING = {"mass": 0.5, "Ts": 0.02, "gains": {"ndo.c2": 60000.0}}


def test_a_diverging_sampled_run_names_the_state_the_step_and_the_largest_stable_Ts():
    M, Ts, c2 = DIVERGING["mass"], DIVERGING["Ts"], DIVERGING["gains"]["ndo.c2"]
    run = run_settings(TunerSettings(T=2.0, **DIVERGING))
    assert not run.ok
    # the observer's forward-Euler pole is 1 - c2 Ts / M = -2399: its state z runs away
    assert "the state ndo_z ran away" in run.error
    assert f"c2 Ts / M = 60000 x 0.02 / 0.5 = {c2 * Ts / M:.4g}, above its limit 2" in run.error
    euler_limit = 2.0 * M / c2                    # 16.7 us: z's own step alone
    assert f"2 M / c2 = {euler_limit:.3g} s" in run.error
    largest = float(re.search(r"largest stable Ts at these gains is ([0-9.e+-]+) s",
                              run.error).group(1))
    assert 0.5 * euler_limit < largest <= euler_limit      # the rest of the loop only tightens
    assert f"c2 below 2 M / Ts = {2.0 * M / Ts:.4g} N s/m" in run.way_out
    assert f"Ts of at most {largest:.3g} s" in run.way_out
    # the warnings raised on the way are kept: the refusal-level Ts and the overflow
    assert any("sample period Ts = 0.02 s is unstable" in w for w in run.warnings)
    assert any("overflow" in w for w in run.warnings)


@pytest.mark.parametrize(("settings", "words"), [
    (TunerSettings(offset=0.1, T=1.0), "lower the reference offset or amplitude"),
    (TunerSettings(plant="/no/such/file.json", T=1.0), "Table 1 preset"),
    (TunerSettings(gains={"pbc.eta_gain": -5.0}, T=1.0), "within the range named"),
])
def test_every_failure_has_a_way_out(settings, words):
    run = run_settings(settings)
    assert not run.ok
    assert words in run.way_out


def test_the_settings_of_a_run_in_one_line():
    from pmctl.app.failures import describe_settings  # noqa: PLC0415

    text = describe_settings(TunerSettings(mass=2.0, model_mass=2.5, Ts=0.005,
                                           gains={"pbc.eta_gain": 500.0}))
    assert text.startswith("pbcndo (eta_gain 500), plant C2 at 2 kg, model C at 2.5 kg, ")
    assert "Ts 5 ms" in text


def test_page_shows_a_failures_way_out_and_its_warnings():
    TunerPage = pytest.importorskip("pmctl.app.page").TunerPage

    page = TunerPage(TunerSettings(T=2.0, mass=0.5, Ts=0.02), debounce=0.0)
    assert _settled(page)
    page._gain_widgets["ndo.c2"].value = math.log10(60000.0)      # a log slider
    assert _settled(page)
    assert "data-state='failed'" in page.status.object
    assert "the state ndo_z ran away" in page.error.object
    assert "<b>Way out</b>" in page.error.object
    assert f"the plots show run {page.last_good.number}: pbcndo (" in page.error.object
    assert "id='pmctl-warnings'" in page.notes.object
    assert "sample period Ts = 0.02 s is unstable" in page.notes.object
    page.runner.close()


# --- the controller's model apart from the plant --------------------------------------


def test_the_controllers_mass_and_set_apart_from_the_plants():
    settings = TunerSettings(mass=3.0, model_mass=2.0, model="plant", plant="C1", T=1.0)
    loop = build_loop(settings)
    assert loop.params["plant.M"] == 3.0
    assert loop.params["pbc.M"] == loop.params["ndo.M"] == 2.0
    run = run_settings(settings)
    controller, observer = pmctl.controller_blocks("pbcndo", "C1", M=2.0)
    by_hand = pmctl.simulate(pmctl.closed_loop(controller, observer=observer,
                                               plant=pmctl.muscle_plant("C1", M=3.0),
                                               disturbance=pmctl.friction(10.0)), T=1.0)
    assert run.metrics == pmctl.metrics(by_hand)
    namespace, _ = _exec_snippet(settings)
    assert pmctl.metrics(namespace["resp"]) == run.metrics
    assert TunerSettings.from_json(settings.to_json()) == settings
    # by default the controller's mass is the plant's: no mismatch
    assert build_loop(TunerSettings(mass=4.0)).params["pbc.M"] == 4.0
    with pytest.raises(ValueError, match=r"model_mass .* must be a finite number > 0 kg"):
        TunerSettings(model_mass=0.0).check()


# --- number fields ------------------------------------------------------------------


def test_a_number_field_refuses_values_outside_its_bound():
    pytest.importorskip("panel")
    from pmctl.app.fields import SliderField  # noqa: PLC0415

    bound = pmctl.pbc_controller().pmctl_block.bounds["eta_gain"]       # >= 0 N s/m
    seen = []
    field = SliderField("pbc.eta_gain", "eta_gain [N s/m]", 0.5, 5000.0, 50.0, bound=bound,
                        log=True, on_change=seen.append)
    field.input.value = 20000.0                 # beyond the slider: taken, the range widens
    assert seen == [20000.0]
    assert field.slider.end == pytest.approx(math.log10(20000.0))
    field.input.value = -1.0
    assert seen == [20000.0]                    # refused: nothing runs
    assert field.input.value == 20000.0
    assert field.refused == ("-1 refused: pbc.eta_gain (damping injection gain eta_gain) "
                             "must be >= 0 N s/m; it stays 20000")
    field.slider.value = math.log10(123.4)      # a drag: 3 significant digits
    assert seen[-1] == 123.0
    assert field.input.value == 123.0
    assert field.refused == ""


# --- C code and FMU ---------------------------------------------------------------------


def test_the_c_code_zip_is_the_pages_controller(tmp_path):
    from pmctl.app.deploy import c_code  # noqa: PLC0415
    from pmctl.codegen import build  # noqa: PLC0415

    settings = TunerSettings(Ts=0.005, T=1.0, model_mass=2.0, gains={"pbc.eta_gain": 500.0})
    download = c_code(settings)
    archive = zipfile.ZipFile(io.BytesIO(download.data))
    assert sorted(archive.namelist()) == ["pmctl_ctrl.c", "pmctl_ctrl.h", "pmctl_ctrl.json",
                                          "pmctl_tuner.json"]
    manifest = json.loads(archive.read("pmctl_ctrl.json"))
    assert manifest["params"]["Ts"] == 0.005
    assert manifest["params"]["pbc.eta_gain"] == 500.0
    assert manifest["params"]["pbc.M"] == manifest["params"]["ndo.M"] == 2.0   # the model's
    assert TunerSettings.from_json(archive.read("pmctl_tuner.json").decode()) == settings
    # software in the loop: the compiled zip in place of the Python blocks, the same run
    archive.extractall(tmp_path)
    compiled = build(tmp_path)
    with pytest.warns(UserWarning, match="within a factor 2"):
        resp = simulate_sampled(build_loop(settings), T=1.0, Ts=0.005, digital=compiled,
                                params=settings.gains, rtol=1e-8, atol=1e-10)
    assert pmctl.metrics(resp) == pytest.approx(run_settings(settings).metrics, rel=1e-9)
    assert any("within a factor 2 of the largest stable Ts" in w for w in download.warnings)


def test_the_fmu_carries_the_gains_and_the_sample_period():
    from pmctl.app.deploy import fmu  # noqa: PLC0415

    download = fmu(TunerSettings(controller="pid", Ts=0.002, gains={"pid.kp": 2.5e7}))
    assert download.filename == "pmctl_ctrl.fmu"
    archive = zipfile.ZipFile(io.BytesIO(download.data))
    names = archive.namelist()
    assert "modelDescription.xml" in names
    assert any(n.startswith("binaries/") and n.endswith("pmctl_ctrl.so") for n in names)
    description = archive.read("modelDescription.xml").decode()
    assert 'stepSize="0.002"' in description
    kp = description.split('name="pid.kp"', 1)[1].split("</ScalarVariable>", 1)[0]
    assert 'start="25000000.0"' in kp


@pytest.mark.parametrize(("settings", "words"), [
    (TunerSettings(), "choose a sample period Ts > 0 s"),
    (TunerSettings(controller="smc", Ts=0.005), "choose one of those controllers"),
])
def test_c_code_is_refused_with_a_way_out(settings, words):
    from pmctl.app.deploy import c_code  # noqa: PLC0415

    with pytest.raises(ValueError, match=words):
        c_code(settings)


def test_the_pressure_legend_lists_P_cmd_only_behind_a_valve():
    TunerPage = pytest.importorskip("pmctl.app.page").TunerPage

    def labels(page):
        legend = next(m for m in page.plots.p_figure.above if m.name == "pmctl-legend-P")
        return [item.label.value for item in legend.items]

    page = TunerPage(TunerSettings(T=1.0, valve_tau=0.02), debounce=0.0)
    assert _settled(page)
    assert "P_cmd" in page.last_good.resp.output_labels
    assert labels(page) == ["P_cmd (controller's, before valve or drive)", "P (at the muscle)"]
    page.f["valve_tau"].input.value = 0.0                     # no valve: P is the command
    assert _settled(page)
    assert labels(page) == ["P (at the muscle)"]
    page.runner.close()


def test_the_export_bar_refuses_an_unstable_Ts_with_a_way_out():
    pytest.importorskip("panel")
    from pmctl.app.downloads import ExportBar  # noqa: PLC0415

    settings = TunerSettings()
    bar = ExportBar(lambda: settings)
    bar.enable(settings)                                     # continuous: nothing to sample
    assert bar.c_button.disabled
    assert bar.fmu_button.disabled
    assert "choose Ts &gt; 0" in bar.message.object
    settings = TunerSettings(T=2.0, **DIVERGING)
    bar.enable(settings)
    assert not bar.c_button.disabled
    assert bar.message.object == ""
    with pytest.raises(ValueError, match=r"Ts = 0\.02 s is unstable"):
        bar._code("c_code")
    assert "data-kind='refused'" in bar.message.object
    assert "Way out: choose a sample period Ts at or below the largest stable one" in \
        bar.message.object
    settings.gains = {"ndo.c2": 600.0}
    settings.mass, settings.Ts = 3.0, 0.001
    assert bar._code("c_code").read()[:2] == b"PK"           # a zip
    assert "pmctl_ctrl_c.zip" in bar.message.object
    assert "Ts = 1 ms" in bar.message.object


def test_the_first_run_is_kept_while_the_coefficient_file_is_unchanged(muscle_file):
    from pmctl.app.runs import first_run  # noqa: PLC0415

    settings = TunerSettings(plant=muscle_file, T=0.5)
    run = first_run(settings)
    assert first_run(TunerSettings(plant=muscle_file, T=0.5)) is run
    pmctl.save_coefficients("C2", muscle_file)                  # a new file, a new run
    os.utime(muscle_file, ns=(time.time_ns(), time.time_ns() + 10**9))
    again = first_run(settings)
    assert again is not run
    assert again.metrics == run_settings(settings).metrics
    assert again.metrics != run.metrics
