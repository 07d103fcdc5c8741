"""Sliding-mode and ADRC blocks against the closed forms of their designed dynamics."""

import math

import control as ct
import numpy as np
import pytest
from conftest import constant_force, constant_reference

from pmctl import (
    CONTROLLERS,
    TABLE1,
    adrc_controller,
    closed_loop,
    controller_blocks,
    friction,
    muscle_plant,
    rest_state,
    signal,
    simulate,
    smc_controller,
)
from pmctl.blocks.adrc import eso_step_response
from pmctl.blocks.loops import paper_loop
from pmctl.model.laws import net_muscle_force, pressure_for_net_force
from pmctl.sim.batch import simulate_batch
from pmctl.sim.sampled import simulate_sampled

M = 3.0
C = TABLE1["C"]


def _surface(resp, slope):
    return (signal(resp, "v") - signal(resp, "v_ref")) + slope * signal(resp, "e")


def _nominal_loop(controller, disturbance=None, reference=None):
    return closed_loop(controller, plant=muscle_plant("C", M=M),
                       disturbance=friction(0.0) if disturbance is None else disturbance,
                       reference=reference)


def test_registry_knows_both_controllers():
    assert {"smc", "adrc"} <= set(CONTROLLERS)
    smc, none = controller_blocks("smc", "C", M=M)
    adrc, also_none = controller_blocks("adrc", "C", M=M)
    assert none is None
    assert also_none is None
    assert smc.pmctl_block.gains == ("slope", "switching_gain", "boundary_layer")
    assert adrc.pmctl_block.gains == ("omega_c", "omega_o")
    assert closed_loop("smc").state_labels == ["plant_x", "plant_v"]
    assert closed_loop("adrc").state_labels == ["adrc_z1", "adrc_z2", "adrc_z3", "plant_x",
                                                "plant_v"]
    assert paper_loop("adrc").ninputs == 0


@pytest.mark.parametrize(("factory", "kwargs", "message"), [
    (smc_controller, {"boundary_layer": 0.0}, r"smc.boundary_layer \(boundary layer width\)"),
    (smc_controller, {"slope": -1.0}, r"smc.slope .* must be > 0 1/s"),
    (smc_controller, {"switching_gain": -1.0}, r"smc.switching_gain .* must be >= 0 N"),
    (adrc_controller, {"omega_o": 0.0}, r"adrc.omega_o \(observer bandwidth omega_o\)"),
    (adrc_controller, {"omega_c": math.nan}, r"adrc.omega_c .* must be > 0 rad/s"),
    (adrc_controller, {"P_min": 3e5, "P_max": 2e5}, r"P_max > P_min"),
])
def test_bad_gains_name_the_quantity(factory, kwargs, message):
    with pytest.raises(ValueError, match=message):
        factory(**kwargs)


# --- sliding mode -----------------------------------------------------------------------------

SLOPE, K, PHI = 30.0, 30.0, 0.1


def _smc_run(e0, v0, T, dt=1e-3):
    loop = _nominal_loop(smc_controller("C", M=M, slope=SLOPE, switching_gain=K,
                                        boundary_layer=PHI))
    x_ref0 = rest_state(loop)[0]                       # eq. 54 at t = 0: at rest, 8 mm
    return simulate(loop, T=T, dt=dt, x0={"plant_x": x_ref0 + e0, "plant_v": v0})


def test_inside_the_layer_the_surface_decays_with_its_designed_time_constant():
    e0, v0 = 2e-3, -0.03                               # s0 = 0.03 m/s, inside phi = 0.1 m/s
    s0 = v0 + SLOPE * e0
    resp = _smc_run(e0, v0, T=0.5)
    t = resp.time
    a = K / (M * PHI)                                  # 1 / (M phi / K)
    assert _surface(resp, SLOPE) == pytest.approx(s0 * np.exp(-a * t), abs=2e-7)
    # and the error follows e' = s - Lambda e
    e = e0 * np.exp(-SLOPE * t) + s0 * (np.exp(-a * t) - np.exp(-SLOPE * t)) / (SLOPE - a)
    assert signal(resp, "e") == pytest.approx(e, abs=1e-8)


def test_outside_the_layer_the_surface_reaches_it_in_the_predicted_time():
    e0, v0 = 1e-2, 0.0                                 # s0 = 0.3 m/s = 3 phi
    s0 = v0 + SLOPE * e0
    resp = _smc_run(e0, v0, T=0.2, dt=1e-4)
    t, s = resp.time, _surface(resp, SLOPE)
    reach = M * (s0 - PHI) / K                         # 20 ms
    inside = np.argmax(s <= PHI)
    crossed = np.interp(PHI, [s[inside], s[inside - 1]], [t[inside], t[inside - 1]])
    assert crossed == pytest.approx(reach, abs=1e-6)
    expected = np.where(t < reach, s0 - K * t / M,
                        PHI * np.exp(-K * (t - reach) / (M * PHI)))
    assert s == pytest.approx(expected, abs=2e-7)


def test_smc_linearised_poles_are_the_surface_and_layer_poles():
    loop = _nominal_loop(smc_controller("C", M=M, slope=12.0, switching_gain=20.0,
                                        boundary_layer=0.05),
                         reference=constant_reference(0.023))
    poles = np.sort(ct.linearize(loop, rest_state(loop), []).poles().real)
    assert poles == pytest.approx(np.sort([-12.0, -20.0 / (M * 0.05)]), rel=1e-6)


def test_smc_holds_a_constant_force_with_the_layer_offset():
    d = 6.0                                            # e -> phi d / (K Lambda)
    loop = _nominal_loop(smc_controller("C", M=M, slope=SLOPE, switching_gain=K,
                                        boundary_layer=PHI),
                         disturbance=constant_force(d), reference=constant_reference(0.023))
    resp = simulate(loop, T=1.0)
    assert signal(resp, "e")[-1] == pytest.approx(PHI * d / (K * SLOPE), rel=1e-6)


# --- ADRC -------------------------------------------------------------------------------------

WC, WO = 15.0, 60.0


def test_eso_estimates_a_constant_force_with_its_designed_poles():
    d = 12.0
    loop = _nominal_loop(adrc_controller("C", M=M, omega_c=WC, omega_o=WO),
                         disturbance=constant_force(d))
    resp = simulate(loop, T=0.5, dt=1e-3)
    expected = d / M * eso_step_response(resp.time, WO)
    assert signal(resp, "adrc_z3") == pytest.approx(expected, abs=1e-7)


def test_eso_step_response_is_the_inverse_laplace_of_its_transfer_function():
    t = np.linspace(0.0, 0.2, 201)
    step = ct.step_response(ct.tf([WO**3], np.poly([-WO] * 3)), t).outputs
    assert eso_step_response(t, WO) == pytest.approx(step, abs=1e-10)


def test_adrc_tracking_error_is_the_designed_linear_loop():
    """On the nominal plant, (e, e', x - z1, x' - z2, f - z3) is exactly an LTI system."""
    d = 12.0
    loop = _nominal_loop(adrc_controller("C", M=M, omega_c=WC, omega_o=WO),
                         disturbance=constant_force(d))
    resp = simulate(loop, T=1.0, dt=1e-3)
    A = np.array([[0, 1, 0, 0, 0],
                  [-WC**2, -2 * WC, WC**2, 2 * WC, 1],
                  [0, 0, -3 * WO, 1, 0],
                  [0, 0, -3 * WO**2, 0, 1],
                  [0, 0, -WO**3, 0, 0]], dtype=float)
    lti = ct.ss(A, np.zeros((5, 1)), np.eye(5), np.zeros((5, 1)))
    expected = ct.initial_response(lti, resp.time, [0, 0, 0, 0, d / M]).outputs
    assert signal(resp, "e") == pytest.approx(expected[0], abs=1e-9)
    assert signal(resp, "x") - signal(resp, "adrc_z1") == pytest.approx(expected[2], abs=1e-9)


def test_adrc_linearised_loop_has_the_designed_poles():
    loop = _nominal_loop(adrc_controller("C", M=M, omega_c=WC, omega_o=WO),
                         reference=constant_reference(0.023))
    A = ct.linearize(loop, rest_state(loop), []).A
    designed = np.polymul(np.poly([-WC] * 2), np.poly([-WO] * 3))
    # the characteristic polynomial: well conditioned where repeated roots are not
    assert np.poly(A) == pytest.approx(designed, rel=1e-6)


def test_adrc_poles_move_on_a_plant_other_than_the_nominal():
    loop = closed_loop(adrc_controller("C", M=M, omega_c=WC, omega_o=WO),
                       plant=muscle_plant("C2", M=M), disturbance=friction(0.0),
                       reference=constant_reference(0.023))
    # equilibrium on x_ref: P holds C2 at rest, and z3 = -u_a / M cancels the model error
    P_eq = pressure_for_net_force(M * 9.81, 0.023, 0.0, TABLE1["C2"])[0]
    z3 = -(net_muscle_force(P_eq, 0.023, 0.0, C) - M * 9.81) / M
    eq = np.array([0.023, 0.0, z3, 0.023, 0.0])     # z1, z2, z3, x, v
    assert loop._rhs(0.0, eq, np.zeros(0)) == pytest.approx(np.zeros(5), abs=1e-9)
    A = ct.linearize(loop, eq, []).A
    designed = np.polymul(np.poly([-WC] * 2), np.poly([-WO] * 3))
    assert np.max(np.abs(np.poly(A) / designed - 1.0)) > 1e-3


def test_adrc_sampled_observer_is_one_forward_euler_step_per_sample():
    Ts = 0.005
    loop = paper_loop("adrc", plant="C2")
    resp = simulate_sampled(loop, T=0.2, Ts=Ts)
    p = {k.split(".", 1)[1]: v for k, v in loop.params.items() if k.startswith("adrc.")}
    x, v, P = signal(resp, "x"), signal(resp, "v"), signal(resp, "P")
    z = np.vstack([signal(resp, f"adrc_z{i}") for i in (1, 2, 3)])
    wo = p["omega_o"]
    for k in range(z.shape[1] - 1):
        miss = x[k] - z[0, k]
        applied = net_muscle_force(P[k], x[k], v[k], C) - M * 9.81
        step = [z[1, k] + 3 * wo * miss, z[2, k] + applied / M + 3 * wo**2 * miss,
                wo**3 * miss]
        assert z[:, k + 1] == pytest.approx(z[:, k] + Ts * np.array(step), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("controller", ["smc", "adrc"])
def test_batch_members_equal_their_single_runs(controller):
    masses = np.array([2.7, 3.0, 3.4])
    loop = paper_loop(controller, plant="C2")
    batch = simulate_batch(loop, {"plant.M": masses}, T=2.0)
    for i, mass in enumerate(masses):
        single = simulate(loop, T=2.0, params={"plant.M": mass})
        assert batch.signal("x")[i] == pytest.approx(signal(single, "x"), abs=1e-6)


@pytest.mark.parametrize("factory", [smc_controller, adrc_controller])
def test_outputs_on_stacked_members_equal_scalar_outputs(factory):
    block = factory("C", M=M)
    rng = np.random.default_rng(3)
    u = np.vstack([rng.uniform(0.01, 0.035, 5), rng.uniform(-0.03, 0.03, 5),
                   rng.uniform(0.01, 0.035, 5), rng.uniform(-0.03, 0.03, 5),
                   rng.uniform(-0.04, 0.04, 5)])
    state = np.vstack([u[0] + 1e-4, u[1], rng.uniform(-1, 1, 5)])[:block.nstates]
    params = dict(block.params)
    stacked = block.outfcn(0.0, state, u, params)
    for i in range(5):
        assert stacked[0, i] == block.outfcn(0.0, state[:, i], u[:, i], params)[0]
    if block.nstates:
        rates = block.updfcn(0.0, state, u, params)
        for i in range(5):
            assert rates[:, i] == pytest.approx(block.updfcn(0.0, state[:, i], u[:, i], params),
                                                rel=1e-14)
