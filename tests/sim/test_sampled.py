"""Sampled-data control against exact discretisation and the paper law's sampling limit."""

import math

import control as ct
import numpy as np
import pytest

from pmctl import (
    closed_loop,
    friction,
    muscle_plant,
    ndo,
    pbc_controller,
    reference,
    rest_state,
    simulate,
)
from pmctl import signal as sig
from pmctl.blocks._block import hold_factors
from pmctl.blocks.stability import SamplingMarginWarning
from pmctl.sim.sampled import position_sensor, simulate_sampled

A = np.array([[0.0, 1.0], [-2.0, -0.5]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0]])
EXACT = {"method": "DOP853", "rtol": 1e-13, "atol": 1e-15}


def _linear_loop(controller):
    plant = ct.ss(A, B, C, 0.0, inputs=["u"], outputs=["y"], states=["p", "q"], name="lin")
    ref = ct.nlsys(None, lambda t, x, u, p: np.array([1.0]), inputs=[], outputs=["r"],
                   name="src")
    return ct.interconnect([ref, controller, plant], outlist=["lin.y", "ctrl.u"],
                           outputs=["y", "u"], name="sampled")


@pytest.mark.parametrize("Ts", [0.05, 0.2])
def test_static_gain_matches_the_exact_zoh_discretisation(Ts):
    k = 3.0
    ctrl = ct.nlsys(None, lambda t, x, u, p: np.array([k * (u[0] - u[1])]),
                    inputs=["r", "y"], outputs=["u"], name="ctrl")
    resp = simulate_sampled(_linear_loop(ctrl), T=4.0, Ts=Ts, digital=["ctrl"], x0=[0.0, 0.0],
                            **EXACT)
    d = ct.c2d(ct.ss(A, B, C, 0.0), Ts, method="zoh")
    x = np.zeros(2)
    for kk in range(resp.time.size):
        assert np.max(np.abs(resp.states[:, kk] - x)) < 1e-9
        u = k * (1.0 - (C @ x)[0])
        assert sig(resp, "u")[kk] == pytest.approx(u, abs=1e-9)
        x = d.A @ x + d.B[:, 0] * u


def test_digital_state_advances_by_forward_euler():
    kp, ki, Ts = 2.0, 1.5, 0.1
    ctrl = ct.nlsys(lambda t, x, u, p: np.array([u[0] - u[1]]),
                    lambda t, x, u, p: np.array([kp * (u[0] - u[1]) + ki * x[0]]),
                    inputs=["r", "y"], outputs=["u"], states=["i"], name="ctrl")
    resp = simulate_sampled(_linear_loop(ctrl), T=3.0, Ts=Ts, digital=["ctrl"],
                            x0=[0.0, 0.0, 0.0], **EXACT)
    d = ct.c2d(ct.ss(A, B, C, 0.0), Ts, method="zoh")
    x, i = np.zeros(2), 0.0
    for kk in range(resp.time.size):
        assert np.max(np.abs(resp.states[1:, kk] - x)) < 1e-9
        assert resp.states[0, kk] == pytest.approx(i, abs=1e-12)
        err = 1.0 - (C @ x)[0]
        u = kp * err + ki * i
        x, i = d.A @ x + d.B[:, 0] * u, i + Ts * err


def _pbc_at_rest(eta_gain):
    ref = reference(lambda t: (0.025, 0.0, 0.0))
    loop = closed_loop(pbc_controller(eta_gain=eta_gain), plant=muscle_plant(),
                       disturbance=friction(0.0), reference=ref)
    return loop, rest_state(loop, overrides={"plant_x": 0.026})


def test_pbc_sampling_limit_eta_ts_over_m_below_two():
    # the law's fast mode is -eta/M; held for Ts it is stable only while about eta Ts / M < 2,
    # which for M = 3 kg and Ts = 10 ms is eta_gain < 600 N s/m
    stable_loop, x0 = _pbc_at_rest(550.0)
    stable = simulate_sampled(stable_loop, T=2.0, Ts=0.01, x0=x0)
    assert np.max(np.abs(sig(stable, "e")[-50:])) < 0.5e-3     # decays from 1 mm
    unstable_loop, x0 = _pbc_at_rest(650.0)
    unstable = simulate_sampled(unstable_loop, T=2.0, Ts=0.01, x0=x0)
    assert np.max(np.abs(sig(unstable, "e")[-50:])) > 5e-3     # grows until P saturates
    assert sig(unstable, "P").max() == 600e3


def test_fast_sampling_approaches_the_continuous_loop():
    loop = closed_loop("pbcndo", plant=muscle_plant("C2"), disturbance=friction(10.0))
    continuous = simulate(loop, T=4.0, dt=0.001)
    sampled = simulate_sampled(loop, T=4.0, Ts=0.001)
    assert np.max(np.abs(sig(sampled, "x") - sig(continuous, "x"))) < 2e-4


def test_sensor_quantises_and_filters_the_difference():
    sensor = position_sensor(resolution=1e-4, velocity_tau=0.02)
    sensor.reset()
    Ts, c = 0.01, 0.01                    # a ramp of 10 mm/s, on the quantisation grid
    alpha = Ts / (0.02 + Ts)
    for k in range(30):
        x_m, v_m = sensor.measure(0.02 + c * k * Ts, Ts)
        assert x_m == pytest.approx(round((0.02 + c * k * Ts) / 1e-4) * 1e-4, abs=1e-15)
        assert v_m == pytest.approx(c * (1 - (1 - alpha) ** k), rel=1e-9, abs=1e-12)


def test_sensor_noise_is_seeded():
    readings = []
    for _ in range(2):
        sensor = position_sensor(resolution=0.0, noise=1e-4, seed=3)
        sensor.reset()
        readings.append([sensor.measure(0.02, 0.01)[0] for _ in range(100)])
    assert readings[0] == readings[1]
    assert np.std(readings[0]) == pytest.approx(1e-4, rel=0.2)
    with pytest.raises(ValueError, match="sensor noise must be a finite number >= 0"):
        position_sensor(noise=-1.0)


def test_loop_with_sensor_runs_and_uses_the_readings():
    loop = closed_loop("pbcndo", plant=muscle_plant("C2"), disturbance=friction(10.0))
    ideal = simulate_sampled(loop, T=2.0)
    coarse = simulate_sampled(loop, T=2.0, sensor=position_sensor(resolution=5e-4))
    assert np.max(np.abs(sig(coarse, "x") - sig(ideal, "x"))) > 1e-5
    with pytest.raises(ValueError, match="no block 'pump' to run digitally"):
        simulate_sampled(loop, T=0.1, digital=["pump"])


def test_check_stability_refuses_an_unstable_sample_period():
    # forward Euler at 20 ms: the observer's own pole 1 - c2 Ts / M = -3
    with pytest.raises(ValueError, match=r"Ts = 0.02 s is unstable .* largest stable Ts"):
        simulate_sampled(closed_loop("pbcndo"), T=0.1, Ts=0.02, check_stability=True)
    with pytest.warns(SamplingMarginWarning, match=r"Ts = 0.02 s is unstable"):
        simulate_sampled(closed_loop("pbcndo"), T=0.1, Ts=0.02, check_stability="warn",
                         engine="python")


def test_the_exact_observer_step_is_the_closed_form_for_held_inputs():
    """z_k+1 = exp(-a Ts) z_k + (1 - exp(-a Ts)) b / a for dz/dt = -a z + b, a = c2 / M."""
    observer = ndo(discretisation="zoh", c2=600.0, M=3.0)
    u = [0.021, 0.003, 0.02, 0.001, 0.0, 250e3]
    z0, Ts = 4.0, 0.01
    a = 600.0 / 3.0
    rate0 = observer.updfcn(0.0, [z0], u, observer.params)[0]
    b = rate0 + a * z0                                  # the held inputs' part
    phi = hold_factors(observer.pmctl_block, observer.pmctl_block.local(observer.params), Ts)
    step = z0 + Ts * phi[0] * rate0
    assert step == pytest.approx(math.exp(-a * Ts) * z0 + (1 - math.exp(-a * Ts)) * b / a,
                                 rel=1e-12)
