"""Closed loops against the closed forms of the paper's error dynamics."""

import control as ct
import numpy as np
import pytest
from conftest import constant_force, constant_reference, second_order_response

from pmctl import (
    closed_loop,
    friction,
    metrics,
    muscle_plant,
    ndo,
    pbc_controller,
    pid_controller,
    reference,
    signal,
    simulate,
)

M = 3.0


def test_loop_signals_states_and_params():
    loop = closed_loop("pbcndo")
    assert loop.output_labels == ["x", "v", "x_ref", "v_ref", "a_ref", "e", "P", "d", "d_hat"]
    assert loop.state_labels == ["plant_x", "plant_v", "ndo_z"]
    assert loop.ninputs == 0
    for key in ("plant.M", "pbc.M", "ndo.M", "pbc.eta_gain", "ndo.c2", "friction.coulomb"):
        assert key in loop.params
    pbc = closed_loop("pbc")
    assert pbc.input_labels == ["d_hat"]
    assert "d_hat" not in pbc.output_labels
    pid = closed_loop("pid")
    assert "pid_i" in pid.state_labels
    assert pid.ninputs == 0


def test_loop_accepts_any_block_with_the_right_signals():
    hold = ct.nlsys(None, lambda t, x, u, params: np.array([250e3]), inputs=["x"],
                    outputs=["P"], name="hold")
    spring_load = ct.nlsys(None, lambda t, x, u, params: np.array([-100.0 * u[0]]),
                           inputs=["x"], outputs=["d"], name="spring")
    loop = closed_loop(hold, disturbance=spring_load)
    resp = simulate(loop, T=0.5)
    assert np.all(signal(resp, "P") == 250e3)
    assert signal(resp, "d") == pytest.approx(-100.0 * signal(resp, "x"), rel=1e-12)


def test_misnamed_block_is_reported():
    bad = ct.nlsys(None, lambda t, x, u, params: np.array([0.0]), inputs=["speed"],
                   outputs=["d"], name="bad")
    with pytest.warns(UserWarning, match="Unused input"):
        closed_loop("pbc", disturbance=bad)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"controller": "lqr"}, r"controller must be one of 'pbc', 'pbcndo', 'pid'"),
    ({"plant": friction()}, r"plant must be a NonlinearIOSystem with inputs \['P', 'd'\]"),
    ({"disturbance": reference()}, r"disturbance must be .* outputs \['d'\]"),
    ({"observer": muscle_plant(name="p2")}, r"observer must be .* outputs \['d_hat'\]"),
])
def test_bad_loop_parts(kwargs, message):
    with pytest.raises(ValueError, match=message):
        closed_loop(**kwargs)


@pytest.mark.parametrize("eta_gain", [50.0, 500.0])
def test_pbc_initial_error_decays_as_the_analytic_linear_system(eta_gain):
    loop = closed_loop(pbc_controller("C", M=M, eta_gain=eta_gain),
                       plant=muscle_plant("C", M=M), disturbance=friction(0.0))
    e0 = 0.002
    resp = simulate(loop, T=5.0, x0={"plant_x": 0.008 + e0})
    expected = second_order_response(M, M + eta_gain, 1 + eta_gain, e0, 0.0, t=resp.time)
    assert np.max(np.abs(signal(resp, "e") - expected)) < 1e-6
    assert abs(signal(resp, "e")[-1]) < 0.1 * e0        # it really decayed


def test_pbc_constant_force_leaves_offset_d_over_one_plus_eta():
    eta, d0 = 50.0, 0.5
    loop = closed_loop(pbc_controller(M=M, eta_gain=eta), plant=muscle_plant(M=M),
                       disturbance=constant_force(d0), reference=constant_reference(0.025))
    resp = simulate(loop, T=8.0)
    expected = second_order_response(M, M + eta, 1 + eta, 0.0, 0.0, ("const", d0), resp.time)
    assert np.max(np.abs(signal(resp, "e") - expected)) < 1e-6
    assert signal(resp, "e")[-1] == pytest.approx(d0 / (1 + eta), rel=1e-3)   # 9.8 mm


@pytest.mark.parametrize("eta_gain", [50.0, 500.0])
def test_pbcndo_constant_force_estimate_and_error_are_the_closed_forms(eta_gain):
    d0, c2 = 20.0, 600.0
    loop = closed_loop(pbc_controller(M=M, eta_gain=eta_gain), observer=ndo(M=M, c2=c2),
                       plant=muscle_plant(M=M), disturbance=constant_force(d0))
    resp = simulate(loop, T=4.0)
    a = c2 / M
    d_hat = signal(resp, "d_hat")
    assert np.max(np.abs(d_hat - d0 * (1 - np.exp(-a * resp.time)))) < 1e-5 * d0
    # M e'' + (M + eta) e' + (1 + eta) e = d - d_hat = d0 exp(-a t), at rest on x_ref(0)
    expected = second_order_response(M, M + eta_gain, 1 + eta_gain, 0.0, 0.0,
                                     ("exp", d0, a), resp.time)
    assert np.max(np.abs(signal(resp, "e") - expected)) < 1e-6
    # storage function of eq. 32 (corrected): V = x1^2/2 + M x2^2/2 + w_tilde^2/2
    x1 = signal(resp, "e")
    x2 = signal(resp, "v") - signal(resp, "v_ref") + x1
    w_tilde = signal(resp, "d") - d_hat
    V = x1**2 / 2 + M * x2**2 / 2 + w_tilde**2 / 2
    assert V[0] == pytest.approx(d0**2 / 2)
    assert np.all(np.diff(V) <= 1e-9 * V[0])
    assert V[-1] < 1e-6 * V[0]


def test_ndo_stays_exact_when_the_pressure_is_clipped():
    d0, c2 = 5.0, 300.0
    loop = closed_loop(pbc_controller(M=M, P_max=300e3), observer=ndo(M=M, c2=c2),
                       plant=muscle_plant(M=M), disturbance=constant_force(d0))
    resp = simulate(loop, T=4.0)
    m = metrics(resp, P_max=300e3)
    assert m["time_at_pressure_limit"] > 0.5               # the crest needs more than 300 kPa
    expected = d0 * (1 - np.exp(-c2 / M * resp.time))
    assert np.max(np.abs(signal(resp, "d_hat") - expected)) < 1e-5 * d0


def test_pid_integral_action_removes_constant_force_offset():
    d0 = 5.0
    loop = closed_loop(pid_controller(kp=3e7, ki=3e8, kd=5e5), plant=muscle_plant(M=M),
                       disturbance=constant_force(d0), reference=constant_reference(0.025))
    resp = simulate(loop, T=3.0)
    e = signal(resp, "e")
    assert np.max(np.abs(e)) > 1e-5             # the load does move the mass first
    assert abs(e[-1]) < 1e-8
    # at the end the integral term alone carries the load: ki * i * H1 = -d0
    h1 = 719.75e-6 - 0.858e-2 * 0.025           # Kn branch at x = 25 mm
    assert 3e8 * signal(resp, "pid_i")[-1] * h1 == pytest.approx(-d0, rel=1e-4)


@pytest.mark.slow
def test_paper_scenario_observer_beats_pbc_alone():
    """Plant C2, controllers on C, 10 N Coulomb friction, eq. 54, 10 s.

    Measured with the default solver: PBCNDO eta 50 RMS 0.68 mm; PBC eta 50
    16.7 mm; PBC eta 500 8.8 mm.
    """
    def rms(controller, observer=None):
        loop = closed_loop(controller, observer=observer, plant=muscle_plant("C2", M=M),
                           disturbance=friction(10.0))
        return metrics(simulate(loop, T=10.0))["rms_error"]

    pbcndo = rms(pbc_controller(M=M, eta_gain=50.0), ndo(M=M))
    pbc50 = rms(pbc_controller(M=M, eta_gain=50.0))
    pbc500 = rms(pbc_controller(M=M, eta_gain=500.0))
    assert pbcndo < pbc500 < pbc50
    assert pbcndo == pytest.approx(0.68e-3, rel=0.02)
    assert pbc50 == pytest.approx(16.7e-3, rel=0.02)
    assert pbc500 == pytest.approx(8.8e-3, rel=0.02)
