"""Block right-hand sides and outputs checked pointwise, without a solver."""

import math

import numpy as np
import pytest
from conftest import G, muscle_force_by_hand

from pmctl import (
    TABLE1,
    friction,
    muscle_plant,
    ndo,
    pbc_controller,
    pid_controller,
    reference,
    spring_breakpoint,
)

C, C2 = TABLE1["C"], TABLE1["C2"]
M = 3.0


def test_plant_signals_and_states():
    plant = muscle_plant()
    assert plant.input_labels == ["P", "d"]
    assert plant.output_labels == ["x", "v"]
    assert plant.state_labels == ["x", "v"]


@pytest.mark.parametrize(("P", "x", "v", "d"), [(200e3, 0.004, 0.0, 0.0), (320e3, 0.03, 0.02, -7.0),
                                                (260e3, 0.02, -0.015, 3.0)])
def test_plant_rhs_is_eq12(P, x, v, d):
    plant = muscle_plant("C2", M=M, damping="inflation")
    dx = plant.dynamics(0.0, [x, v], [P, d])
    assert dx[0] == v
    expected = (muscle_force_by_hand(P, x, v, C2, w=1.0) - M * G + d) / M
    assert dx[1] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("P", [180e3, 300e3])
def test_plant_equilibrium_on_both_spring_branches(P):
    branch = "m" if P < spring_breakpoint(C) else "n"
    K0, K1 = C[f"K{branch}0"], C[f"K{branch}1"]
    x_eq = (C["F0"] + C["F1"] * P - M * G) / (K0 + K1 * P)
    plant = muscle_plant("C", M=M)
    assert plant.dynamics(0.0, [x_eq, 0.0], [P, 0.0]) == pytest.approx([0.0, 0.0], abs=1e-12)
    # and a small offset is pushed back by the spring
    assert plant.dynamics(0.0, [x_eq + 1e-3, 0.0], [P, 0.0])[1] < 0


def test_friction_output_is_smoothed_coulomb_plus_viscous():
    block = friction(coulomb=10.0, viscous=40.0, v_s=2e-3)
    for v in (-0.05, -1e-3, 0.0, 5e-4, 0.03):
        expected = -(10.0 * math.tanh(v / 2e-3) + 40.0 * v)
        assert block.output(0.0, [], [v])[0] == pytest.approx(expected, rel=1e-14, abs=1e-15)
    assert friction(0.0, 0.0).output(0.0, [], [0.3])[0] == 0.0


def test_sine_reference_is_eq54_with_analytic_derivatives():
    ref = reference()
    for t in (0.0, 0.3, 1.0, 2.7, 9.9):
        phase = 0.5 * math.pi * (t - 1.0)
        x, v, a = ref.output(t, [], [])
        assert x == pytest.approx(0.015 * math.sin(phase) + 0.023, abs=1e-15)
        assert v == pytest.approx(0.015 * 0.5 * math.pi * math.cos(phase), abs=1e-15)
        assert a == pytest.approx(-0.015 * (0.5 * math.pi) ** 2 * math.sin(phase), abs=1e-15)


def _central_difference(ref, t, k, h=1e-5):
    return (ref.output(t + h, [], [])[k] - ref.output(t - h, [], [])[k]) / (2 * h)


def test_smooth_step_endpoints_and_derivatives():
    ref = reference("step", x_start=0.01, x_end=0.03, t_step=1.0, rise_time=0.4)
    assert ref.output(0.5, [], []).tolist() == [0.01, 0.0, 0.0]
    assert ref.output(2.0, [], []).tolist() == pytest.approx([0.03, 0.0, 0.0], abs=1e-15)
    assert ref.output(1.2, [], [])[0] == pytest.approx(0.02)     # half way at half time
    for t in (1.05, 1.2, 1.33):
        assert ref.output(t, [], [])[1] == pytest.approx(_central_difference(ref, t, 0), rel=1e-6)
        assert ref.output(t, [], [])[2] == pytest.approx(_central_difference(ref, t, 1), rel=1e-5)


def test_user_reference_function():
    ref = reference(lambda t: (0.02 + 0.001 * t, 0.001, 0.0), name="ramp")
    assert ref.output(2.0, [], []).tolist() == pytest.approx([0.022, 0.001, 0.0])
    assert ref.params == {}


def _pbc_input(x, v, t_ref, d_hat=0.0):
    x_ref, v_ref, a_ref = reference().output(t_ref, [], [])
    return [x, v, x_ref, v_ref, a_ref, d_hat], (x_ref, v_ref, a_ref)


@pytest.mark.parametrize("eta_gain", [50.0, 500.0])
@pytest.mark.parametrize(("x", "v", "t_ref"), [(0.009, 0.001, 0.2),   # low pressure, Km branch
                                               (0.036, 0.01, 2.2),    # high pressure, Kn branch
                                               (0.024, 0.02, 1.1)])
def test_pbc_on_nominal_plant_gives_the_linear_error_dynamics(eta_gain, x, v, t_ref):
    d = 4.0
    u, (x_ref, v_ref, a_ref) = _pbc_input(x, v, t_ref, d_hat=1.5)
    P = pbc_controller("C", M=M, eta_gain=eta_gain).output(0.0, [], u)[0]
    assert 0 < P < 600e3
    accel = muscle_plant("C", M=M).dynamics(0.0, [x, v], [P, d])[1]
    e, de, dde = x - x_ref, v - v_ref, accel - a_ref
    # M e'' + (M + eta) e' + (1 + eta) e = d - d_hat
    assert M * dde + (M + eta_gain) * de + (1 + eta_gain) * e == pytest.approx(d - 1.5, abs=1e-9)


def test_pbc_uses_the_branch_its_pressure_lies_on():
    p_star = spring_breakpoint(C)
    pbc = pbc_controller("C", M=M)
    for t_ref in np.linspace(0.0, 4.0, 41):
        u, _ = _pbc_input(reference().output(t_ref, [], [])[0], 0.0, t_ref)
        P = pbc.output(0.0, [], u)[0]
        branch = "m" if P < p_star else "n"
        h1 = C["F1"] - C[f"K{branch}1"] * u[0]
        k0 = C[f"K{branch}0"]
        # eq. 38 with the branch's own K0, K1 (v = 0, so B drops out)
        numerator = (M * u[4] - M * (0.0 - u[3]) + k0 * u[0] - (u[0] - u[2]) + M * G - C["F0"]
                     - 50.0 * ((0.0 - u[3]) + (u[0] - u[2])))
        assert P == pytest.approx(numerator / h1, rel=1e-12)


def test_pbc_generalised_law():
    slope, stiffness, eta = 20.0, 400.0, 60.0
    u, (x_ref, v_ref, a_ref) = _pbc_input(0.03, 0.01, 2.2)
    P = pbc_controller(M=M, eta_gain=eta, slope=slope, stiffness=stiffness).output(0, [], u)[0]
    accel = muscle_plant(M=M).dynamics(0.0, [0.03, 0.01], [P, 0.0])[1]
    e, de, dde = 0.03 - x_ref, 0.01 - v_ref, accel - a_ref
    lhs = M * dde + (M * slope + eta) * de + (stiffness + eta * slope) * e
    assert lhs == pytest.approx(0.0, abs=1e-9)


def test_pbc_clips_pressure():
    u, _ = _pbc_input(0.008, 0.0, 0.0, d_hat=-500.0)     # huge demand
    assert pbc_controller(P_max=400e3).output(0.0, [], u)[0] == 400e3
    u, _ = _pbc_input(0.008, 0.0, 0.0, d_hat=+500.0)
    assert pbc_controller(P_min=50e3).output(0.0, [], u)[0] == 50e3


@pytest.mark.parametrize("P", [120e3, 240e3, 380e3, 600e3])
@pytest.mark.parametrize(("x", "v", "t_ref"), [(0.01, 0.003, 0.4), (0.033, -0.02, 3.1)])
def test_ndo_estimate_obeys_first_order_law_for_any_applied_pressure(P, x, v, t_ref):
    c1, c2, d = 7.0, 450.0, -6.0
    observer = ndo("C", M=M, c1=c1, c2=c2)
    x_ref, v_ref, a_ref = reference().output(t_ref, [], [])
    u = [x, v, x_ref, v_ref, a_ref, P]
    z = 2.5
    d_hat = observer.output(0.0, [z], u)[0]
    e, de = x - x_ref, v - v_ref
    assert d_hat == pytest.approx(z + c1 * e + c2 * (de + e), rel=1e-14)
    # d/dt d_hat = z' + c1 x1' + c2 x2', with x2' = e'' + e' from the nominal plant
    dde = muscle_plant("C", M=M).dynamics(0.0, [x, v], [P, d])[1] - a_ref
    z_dot = observer.dynamics(0.0, [z], u)[0]
    d_hat_dot = z_dot + c1 * de + c2 * (dde + de)
    assert d_hat_dot == pytest.approx(c2 / M * (d - d_hat), rel=1e-9)


def test_pid_holds_gravity_at_zero_error():
    pid = pid_controller(kp=1e7, ki=1e8, kd=1e5)
    P = pid.output(0.0, [0.0], [0.025, 0.0, 0.025, 0.0])[0]
    assert muscle_plant("C", M=M).dynamics(0.0, [0.025, 0.0], [P, 0.0])[1] == pytest.approx(
        0.0, abs=1e-10)
    no_ff = pid_controller(kp=1e7, ki=1e8, kd=1e5, feedforward=False)
    assert no_ff.output(0.0, [0.0], [0.025, 0.0, 0.025, 0.0])[0] == 0.0


def test_pid_terms_and_back_calculation():
    kp, ki, kd, t_track = 1e6, 2e6, 3e4, 0.1
    pid = pid_controller(kp, ki, kd, feedforward=False, t_track=t_track, P_max=300e3)
    x, v, x_ref, v_ref, i = 0.02, 0.01, 0.022, 0.0, 0.05
    raw = kp * (x_ref - x) + ki * i + kd * (v_ref - v)
    assert raw == pytest.approx(101700.0)
    assert pid.output(0.0, [i], [x, v, x_ref, v_ref])[0] == pytest.approx(raw)
    assert pid.dynamics(0.0, [i], [x, v, x_ref, v_ref])[0] == pytest.approx(x_ref - x)
    i = 0.2                                    # raw 401700 Pa, clipped at 300 kPa
    raw = kp * (x_ref - x) + ki * i + kd * (v_ref - v)
    assert pid.output(0.0, [i], [x, v, x_ref, v_ref])[0] == 300e3
    expected = (x_ref - x) + (300e3 - raw) / (ki * t_track)
    assert pid.dynamics(0.0, [i], [x, v, x_ref, v_ref])[0] == pytest.approx(expected)


def test_pid_filtered_derivative():
    pid = pid_controller(0.0, 0.0, 1e4, feedforward=False, derivative="filtered", tau_d=0.02)
    assert pid.state_labels == ["i", "f"]
    eps, f = 0.003, 0.001
    state, u = [0.0, f], [0.02 - eps, 0.5, 0.02, -0.5]   # v, v_ref are not used
    assert pid.output(0.0, state, u)[0] == pytest.approx(1e4 * (eps - f) / 0.02)
    assert pid.dynamics(0.0, state, u)[1] == pytest.approx((eps - f) / 0.02)
