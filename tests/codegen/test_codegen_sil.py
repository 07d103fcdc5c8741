"""Software in the loop: the compiled controller against pmctl.sim.sampled with the Python blocks.

Double build: P at every sample within 1e-12 relative of the Python run, over 10 s of the
paper's scenario (eq. 54, 10 N Coulomb, controller on C) on plants C, C1 and C2, with and
without sensor noise. Float build: within the figures stated in docs/howto/deploying.md.
"""

import numpy as np
import pytest
from codegen_support import (
    NOISE,
    compiled_for,
    compiler,  # noqa: F401 - fixture
    loop_for,
    python_run,
    sil_run,
)

from pmctl import closed_loop, pressure_valve, signal
from pmctl.codegen import build, generate_c
from pmctl.sim.sampled import simulate_sampled

#: The float build's deviation from the Python (double) run, as stated in
#: docs/howto/deploying.md: PBCNDO over 10 s of the paper's scenario.
FLOAT_BOUNDS = {0.0: {"P": 2e3, "e": 1e-5, "rms": 5e-4},        # [Pa], [m], relative
                NOISE: {"P": 3e4, "e": 3e-4, "rms": 5e-3}}
#: One float step from the double run's state and inputs: deviation of P [Pa].
FLOAT_STEP_BOUND = 0.5


@pytest.fixture
def build_dir(tmp_path_factory):
    return str(tmp_path_factory.getbasetemp() / "codegen")


def relative(a, b):
    return np.abs(a - b) / np.maximum(np.abs(b), 1.0)     # P >= 0; 1 Pa floor where P = 0


@pytest.mark.slow
@pytest.mark.parametrize("noise", [0.0, NOISE])
@pytest.mark.parametrize("plant", ["C", "C1", "C2"])
def test_double_build_reproduces_the_python_loop(plant, noise, build_dir, compiler):  # noqa: F811
    python = python_run("pbcndo", plant, noise)
    sil = sil_run("pbcndo", plant, noise, "double", build_dir)
    assert sil.time.size == python.time.size == 1001
    assert np.max(relative(signal(sil, "P"), signal(python, "P"))) <= 1e-12
    assert np.max(np.abs(signal(sil, "d_hat") - signal(python, "d_hat"))) <= 1e-9
    assert np.max(np.abs(sil.states - python.states)) <= 1e-12
    assert set(sil.controller_status.tolist()) == {0}
    if noise:       # the controller read the sensor, not the plant
        assert np.max(np.abs(sil.controller_inputs["x"] - signal(sil, "x"))) > 2 * NOISE


@pytest.mark.slow
@pytest.mark.parametrize(("controller", "noise"), [("pbc", 0.0), ("pid", 0.0), ("pid", NOISE)])
def test_double_build_of_pbc_and_pid(controller, noise, build_dir, compiler):  # noqa: F811
    # 2 s: the sampled PID is so sensitive that 1e-12 m more initial contraction changes its
    # pressure by hundreds of kPa within 10 s, so agreement there means identical arithmetic
    python = python_run(controller, "C2", noise, T=2.0)
    sil = sil_run(controller, "C2", noise, "double", build_dir, T=2.0)
    assert np.max(relative(signal(sil, "P"), signal(python, "P"))) <= 1e-12


@pytest.mark.slow
@pytest.mark.parametrize(("plant", "noise"), [("C", 0.0), ("C1", 0.0), ("C2", 0.0),
                                              ("C2", NOISE)])
def test_float_build_stays_within_the_stated_figures(plant, noise, build_dir,
                                                     compiler):  # noqa: F811
    python = python_run("pbcndo", plant, noise)
    sil = sil_run("pbcndo", plant, noise, "float", build_dir)
    bound = FLOAT_BOUNDS[noise]
    assert np.max(np.abs(signal(sil, "P") - signal(python, "P"))) <= bound["P"]
    assert np.max(np.abs(signal(sil, "e") - signal(python, "e"))) <= bound["e"]
    rms = [np.sqrt(np.mean(signal(r, "e") ** 2)) for r in (sil, python)]
    assert abs(rms[0] - rms[1]) <= bound["rms"] * rms[1]


@pytest.mark.parametrize("controller", ["pbcndo", "pbc", "pid"])
def test_one_float_step_rounds_like_float(controller, build_dir, compiler):  # noqa: F811
    double = sil_run(controller, "C2", 0.0, "double", build_dir, T=2.0)
    single = compiled_for(controller, "C2", "float", build_dir)
    labels = double.state_labels
    for k in range(double.time.size):
        reading = double.controller_inputs[k]
        single.set_state({**{key: double.states[labels.index(key.replace(".", "_")), k]
                            for key in single.code.states}, "x_last": reading["x"]})
        P = single.step(*(reading[key] for key in ("x", "v", "x_ref", "v_ref", "a_ref"))).P
        assert abs(P - signal(double, "P")[k]) <= FLOAT_STEP_BOUND


def test_run_overrides_reach_the_compiled_controller(build_dir, compiler):  # noqa: F811
    loop = loop_for("pbcndo", "C2")
    compiled = compiled_for("pbcndo", "C2", "double", build_dir)
    params = {"pbc.eta_gain": 500.0, "ndo.c2": 300.0, "plant.M": 3.5}
    python = simulate_sampled(loop, T=1.0, params=params)
    sil = simulate_sampled(loop, T=1.0, params=params, digital=compiled)
    assert np.max(relative(signal(sil, "P"), signal(python, "P"))) <= 1e-12
    assert compiled.params["pbc.eta_gain"] == 50.0      # the compiled defaults are kept


def test_mismatches_between_loop_and_code_are_errors(build_dir, tmp_path, compiler):  # noqa: F811
    loop = loop_for("pbcndo", "C2")
    compiled = build(generate_c(loop, Ts=0.01, out_dir=tmp_path / "a", check_stability=False))
    with pytest.raises(ValueError, match="differs from the compiled controller's Ts"):
        simulate_sampled(loop, T=0.1, Ts=0.005, digital=compiled)
    compiled.set_params({"ndo.c2": 100.0})
    with pytest.raises(ValueError, match=r"ndo.c2 = 100.0 differs from the loop's 600.0"):
        simulate_sampled(loop, T=0.1, digital=compiled)
    with pytest.raises(ValueError, match="replaces blocks"):
        simulate_sampled(loop_for("pid", "C2"), T=0.1, digital=compiled)
    with pytest.raises(ValueError, match="must read the pressure P"):
        simulate_sampled(closed_loop("pbcndo", valve=pressure_valve(0.03)), T=0.1,
                         digital=compiled)


def test_a_failing_law_is_reported_per_sample(tmp_path, compiler):  # noqa: F811
    # starting at 100 mm of contraction, where H1 = F1 - B1 v - K1 x < 0
    loop = loop_for("pbcndo", "C2")
    compiled = build(generate_c(loop, Ts=0.01, out_dir=tmp_path, check_stability=False))
    with pytest.raises(ValueError, match="H1"):
        simulate_sampled(loop, T=0.5, x0=[0.1, 0.0, 0.0])
    sil = simulate_sampled(loop, T=0.5, digital=compiled, x0=[0.1, 0.0, 0.0])
    assert sil.controller_status[0] == 1
    assert signal(sil, "P")[0] == 0.0        # the held pressure before any success: P_min
