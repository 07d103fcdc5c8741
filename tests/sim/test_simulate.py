import warnings

import control as ct
import numpy as np
import pytest
from conftest import constant_force

from pmctl import (
    SimulationError,
    closed_loop,
    friction,
    metrics,
    muscle_plant,
    ndo,
    pbc_controller,
    reference,
    rest_state,
    signal,
    simulate,
    simulate_sampled,
)
from pmctl.codegen import find_compiler


def test_output_grid_is_the_papers_10_ms():
    resp = simulate(closed_loop("pbcndo"), T=1.0)
    assert resp.time.shape == (101,)
    assert np.allclose(np.diff(resp.time), 0.01, rtol=0, atol=1e-12)
    assert resp.time[-1] == 1.0


def test_rest_state_sits_on_the_reference_with_zero_estimate():
    # a reference whose velocity at t = 0 is not zero, so z(0) must compensate c2 x2(0)
    ref = reference(t_shift=0.0)
    loop = closed_loop("pbcndo", reference=ref, observer=ndo(c1=3.0, c2=400.0))
    x0 = rest_state(loop)
    assert x0[loop.state_labels.index("plant_x")] == pytest.approx(0.023)
    assert x0[loop.state_labels.index("plant_v")] == 0.0
    resp = simulate(loop, T=0.02)
    assert signal(resp, "d_hat")[0] == pytest.approx(0.0, abs=1e-12)
    assert signal(resp, "x")[0] == pytest.approx(signal(resp, "x_ref")[0])
    # an overridden plant state still gives d_hat(0) = 0
    resp = simulate(loop, T=0.02, x0={"plant_x": 0.03, "plant_v": 0.01})
    assert signal(resp, "x")[0] == pytest.approx(0.03, abs=1e-15)
    assert signal(resp, "d_hat")[0] == pytest.approx(0.0, abs=1e-12)


def test_params_change_only_the_named_block():
    base = closed_loop("pbcndo", plant=muscle_plant("C2"))
    changed = simulate(base, T=2.0, params={"plant.M": 5.0})
    rebuilt = simulate(closed_loop("pbcndo", plant=muscle_plant("C2", M=5.0)), T=2.0)
    assert np.max(np.abs(signal(changed, "x") - signal(rebuilt, "x"))) < 1e-12
    assert base.params["pbc.M"] == 3.0
    assert base.params["ndo.M"] == 3.0
    # the observer still assumes 3 kg, so it sees the extra weight as a disturbance
    assert signal(changed, "d_hat")[-1] < -15.0


def test_params_also_work_through_plain_input_output_response():
    loop = closed_loop("pbcndo")
    t = np.linspace(0, 1, 101)
    x0 = rest_state(loop)
    # the fast engine takes solve_ivp's very steps (the compiled one, the default, its own)
    ours = simulate(loop, T=1.0, params={"friction.coulomb": 30.0}, engine="fast")
    theirs = ct.input_output_response(loop, t, 0, x0, params={"friction.coulomb": 30.0},
                                      t_eval=t, solve_ivp_method="LSODA",
                                      solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10,
                                                        "max_step": 0.01})
    assert np.array_equal(ours.states, theirs.states)
    compiled = simulate(loop, T=1.0, params={"friction.coulomb": 30.0})
    assert compiled.engine == ("compiled" if find_compiler() else "fast")
    assert np.max(np.abs(compiled.states[0] - theirs.states[0])) < 1e-8
    # outputs on the grid are evaluated for all times at once (numpy's vector sin, tanh)
    assert np.max(np.abs(ours.outputs - theirs.outputs) / (1 + np.abs(theirs.outputs))) < 1e-12
    assert signal(ours, "d").min() < -29.0


@pytest.mark.parametrize(("params", "message"), [
    ({"plant.m": 3.0}, r"unknown parameter 'plant.m' \(did you mean 'plant.M'\?\).*"
                       r"parameters of block 'plant' are plant.F0, plant.F1"),
    ({"mass": 3.0}, r"unknown parameter 'mass' for .*blocks friction, ndo, pbc, plant"),
    ({"plant.M": 0.0}, r"plant.M \(mass M\) must be > 0 kg, got 0.0"),
    ({"friction.coulomb": -1.0}, r"friction.coulomb \(Coulomb friction\) must be >= 0 N"),
    ({"pbc.eta_gain": float("nan")}, r"pbc.eta_gain .* must be >= 0 N s/m, got nan"),
    ({"pbc.P_max": 1e3, "pbc.P_min": 2e3}, r"P_max > P_min"),
    ({"ndo.c2": 0.0}, r"ndo.c2 \(observer gain c2\) must be > 0 N s/m"),
])
def test_bad_params_are_rejected_before_running(params, message):
    with pytest.raises(ValueError, match=message):
        simulate(closed_loop("pbcndo"), T=0.1, params=params)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"T": 0.0}, r"end time T must be a finite number > 0 s"),
    ({"T": float("inf")}, r"end time T"),
    ({"dt": -0.01}, r"output interval dt must be a finite number > 0 s"),
    ({"x0": [0.0, 0.0]}, r"x0 must be 3 finite values"),
    ({"x0": {"plant_q": 0.0}}, r"unknown state 'plant_q'"),
    ({"rtol": 0.0}, r"rtol must be"),
])
def test_bad_run_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        simulate(closed_loop("pbcndo"), **{"T": 0.1, **kwargs})


def test_non_finite_run_is_an_error_not_a_nan_result():
    poison = ct.nlsys(None, lambda t, x, u, params: np.array([np.nan if t > 0.05 else 0.0]),
                      inputs=[], outputs=["d"], name="poison")
    with pytest.raises(SimulationError, match=r"non-finite"):
        simulate(closed_loop("pbc", disturbance=poison), T=0.2)


def test_a_diverging_sampled_loop_names_the_state_that_ran_away():
    # the observer's held step z <- z (1 - c2 Ts / M) over one sample: with c2 Ts / M =
    # 60000 x 0.02 / 0.5 = 2400, far above 2, the observer's state is the one that diverges
    loop = closed_loop(pbc_controller("C", M=0.5, eta_gain=50.0),
                       observer=ndo("C", M=0.5, c2=60000.0), plant=muscle_plant("C2", M=0.5),
                       disturbance=friction(10.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # numpy's overflow on the way out
        with pytest.raises(SimulationError, match=r"between samples at t = [0-9.]+ s failed: "
                                                  r"state ndo_z not finite by t = [0-9.]+ s "
                                                  r"\(the loop diverges"):
            simulate_sampled(loop, T=3.0, Ts=20e-3, check_stability=False)


def test_h1_reaching_zero_is_reported():
    # asking the PBC to track 100 mm, where H1 = F1 - Kn1 x < 0
    far = reference(offset=0.1, amplitude=0.0)
    with pytest.raises(ValueError, match=r"H1 = F1 - B1 v - K1 x"):
        simulate(closed_loop("pbc", reference=far), T=0.1)


def test_solver_defaults_are_accurate():
    loop = closed_loop("pbcndo", plant=muscle_plant("C2"), disturbance=friction(10.0))
    ours = simulate(loop, T=2.5)
    tight = simulate(loop, T=2.5, method="Radau", rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(signal(ours, "x") - signal(tight, "x"))) < 1e-8


def test_metrics_against_hand_computed_values():
    t = np.linspace(0.0, 2.0, 201)
    e = np.where(t < 1.0, 0.0, 2e-3)
    P = np.where(t < 0.5, 0.0, np.where(t < 1.5, 300e3, 600e3))
    resp = ct.TimeResponseData(t, np.vstack([e, P]), output_labels=["e", "P"], issiso=False)
    m = metrics(resp, t_from=1.0)
    assert m["rms_error"] == pytest.approx(2e-3)
    assert m["max_abs_error"] == 2e-3
    assert m["iae"] == pytest.approx(2e-3 * 1.0)
    assert m["ise"] == pytest.approx(4e-6 * 1.0)
    assert m["peak_pressure"] == 600e3
    assert m["time_at_pressure_limit"] == pytest.approx(0.5, abs=0.011)
    assert m["time_outside_model_range"] == pytest.approx(0.5, abs=0.011)
    with pytest.raises(ValueError, match=r"t_from = 5\.0 s leaves fewer than 2 samples"):
        metrics(resp, t_from=5.0)


def test_constant_load_response_keys():
    resp = simulate(closed_loop("pbcndo", disturbance=constant_force(2.0)), T=0.5)
    m = metrics(resp)
    assert set(m) == {"rms_error", "max_abs_error", "iae", "ise", "mean_pressure",
                      "peak_pressure", "time_at_pressure_limit", "time_outside_model_range"}
    assert signal(resp, "d_hat")[-1] == pytest.approx(2.0, rel=1e-6)


def test_signal_lookup():
    resp = simulate(closed_loop("pbcndo"), T=0.1)
    assert np.array_equal(signal(resp, "plant_x"), signal(resp, "x"))
    with pytest.raises(ValueError, match="response has no signal 'y'"):
        signal(resp, "y")


def test_standalone_plant_can_be_simulated_with_a_pressure_input():
    plant = muscle_plant(M=3.0)
    t = np.linspace(0.0, 20.0, 2001)
    P = 300e3
    resp = simulate(plant, T=20.0, inputs=np.vstack([np.full_like(t, P), np.zeros_like(t)]),
                    x0=[0.0, 0.0])
    x_eq = (-103.36 + 719.75e-6 * P - 3.0 * 9.81) / (259.8 + 0.858e-2 * P)
    assert signal(resp, "x")[-1] == pytest.approx(x_eq, abs=1e-7)


def test_pbc_loop_compensation_input():
    loop = closed_loop(pbc_controller(), disturbance=constant_force(3.0))
    resp = simulate(loop, T=1.0, inputs=3.0)          # the exact load fed as d_hat
    assert np.max(np.abs(signal(resp, "e"))) < 1e-9
