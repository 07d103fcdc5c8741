"""The pressure valve against its closed forms, and a loop with a valve."""

import numpy as np
import pytest
from conftest import constant_force, constant_reference

from pmctl import (
    TABLE1,
    closed_loop,
    friction,
    muscle_plant,
    ndo,
    pbc_controller,
    pressure_valve,
    signal,
    simulate,
)


def _step(valve, P0, P1, T):
    t = np.linspace(0.0, T, round(T / 1e-3) + 1)
    return simulate(valve, T=T, dt=1e-3, inputs=np.full((1, t.size), P1), x0=[P0])


def test_step_response_is_the_first_order_exponential():
    tau, P0, P1 = 0.04, 200e3, 320e3
    resp = _step(pressure_valve(tau), P0, P1, 0.3)
    expected = P1 + (P0 - P1) * np.exp(-resp.time / tau)
    assert np.max(np.abs(signal(resp, "P") - expected)) < 1e-6 * P1
    assert signal(resp, "P_dot")[0] == pytest.approx((P1 - P0) / tau)


def test_slew_limit_gives_a_ramp_then_the_exponential():
    tau, rate, P0, P1 = 0.02, 1e6, 200e3, 400e3
    resp = _step(pressure_valve(tau, slew_rate=rate), P0, P1, 0.4)
    P, t = signal(resp, "P"), resp.time
    # ramp while (P1 - P) / tau > rate, i.e. until P = P1 - rate tau = 380 kPa at t = 0.18 s
    t_switch = (P1 - rate * tau - P0) / rate
    ramp = t <= t_switch
    assert np.max(np.abs(P[ramp] - (P0 + rate * t[ramp]))) < 1e-3
    tail = t >= t_switch
    expected = P1 - rate * tau * np.exp(-(t[tail] - t_switch) / tau)
    assert np.max(np.abs(P[tail] - expected)) < 1.0        # Pa, timing of the switch on the grid


def test_command_is_clipped_to_the_valve_range():
    valve = pressure_valve(0.05, P_min=100e3, P_max=500e3)
    assert valve.dynamics(0.0, [300e3], [900e3])[0] == pytest.approx((500e3 - 300e3) / 0.05)
    assert valve.dynamics(0.0, [300e3], [-5.0])[0] == pytest.approx((100e3 - 300e3) / 0.05)


def test_bad_valve_settings():
    with pytest.raises(ValueError, match=r"valve.tau \(valve time constant tau\) must be > 0 s"):
        pressure_valve(0.0)
    with pytest.raises(ValueError, match=r"valve.slew_rate .* must be > 0 Pa/s"):
        pressure_valve(0.03, slew_rate=-1.0)
    with pytest.raises(ValueError, match="P_max > P_min"):
        pressure_valve(P_min=3e5, P_max=2e5)


def test_loop_with_valve_starts_at_rest_and_wires_command_and_pressure():
    loop = closed_loop("pbc", valve=pressure_valve(0.03), disturbance=friction(0.0),
                       reference=constant_reference(0.025))
    assert "P_cmd" in loop.output_labels
    assert loop.state_labels[0] == "valve_P"
    resp = simulate(loop, T=1.0)
    # the valve starts at the pressure that holds the mass, and nothing moves
    assert np.max(np.abs(signal(resp, "e"))) < 1e-9
    assert signal(resp, "P")[0] == pytest.approx(signal(resp, "P_cmd")[0], rel=1e-9)


def test_observer_stays_exact_behind_a_valve():
    d0, c2, M = 5.0, 600.0, 3.0
    loop = closed_loop(pbc_controller(M=M), observer=ndo(M=M, c2=c2), plant=muscle_plant(M=M),
                       disturbance=constant_force(d0), valve=pressure_valve(0.05))
    resp = simulate(loop, T=3.0)
    assert np.max(np.abs(signal(resp, "P") - signal(resp, "P_cmd"))) > 1e3     # the valve lags
    expected = d0 * (1 - np.exp(-c2 / M * resp.time))
    assert np.max(np.abs(signal(resp, "d_hat") - expected)) < 1e-5 * d0


def test_pressure_rate_damping_rule():
    plant = muscle_plant("C", damping="pressure_rate", p_rate_blend=1e3)
    assert plant.input_labels == ["P", "d", "P_dot"]
    c, M, x, v, P = TABLE1["C"], 3.0, 0.02, -0.01, 300e3      # moving down while inflating
    K0, K1 = c["Kn0"], c["Kn1"]
    for rate, (B0, B1) in ((1e6, (c["B0i"], c["B1i"])), (-1e6, (c["B0d"], c["B1d"]))):
        accel = plant.dynamics(0.0, [x, v], [P, 0.0, rate])[1]
        expected = (c["F0"] + c["F1"] * P - (B0 + B1 * P) * v - (K0 + K1 * P) * x - M * 9.81) / M
        assert accel == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ValueError, match="damping rule must be one of"):
        pbc_controller(damping="pressure_rate")
