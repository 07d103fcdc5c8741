"""Stribeck and LuGre friction blocks: closed forms, steady states, bounds, loops, arrays."""

import math

import control as ct
import numpy as np
import pytest
from conftest import G

from pmctl import (
    TABLE1,
    closed_loop,
    friction,
    lugre_friction,
    muscle_plant,
    rest_state,
    signal,
    simulate,
    stribeck_friction,
)
from pmctl.sim.batch import simulate_batch

FC, FS, FV, V_ST = 10.0, 15.0, 40.0, 5e-3
SIGMA0 = 1e5


def stribeck_by_hand(v, Fc=FC, Fs=FS, Fv=FV, v_st=V_ST, v_s=1e-3, shape=2.0):
    """d = -(Fc + (Fs - Fc) exp(-|v / v_st|^shape)) tanh(v / v_s) - Fv v, written out."""
    return -(Fc + (Fs - Fc) * math.exp(-abs(v / v_st) ** shape)) * math.tanh(v / v_s) - Fv * v


def level(v, Fc=FC, Fs=FS, v_st=V_ST, shape=2.0):
    """g(v) of the LuGre model."""
    return Fc + (Fs - Fc) * math.exp(-abs(v / v_st) ** shape)


def curve(v, Fv=FV):
    """Steady-state LuGre friction force F = g(v) sign(v) + Fv v (a force against v)."""
    return level(v) * math.copysign(1.0, v) + Fv * v


# --- Stribeck -------------------------------------------------------------------------------

def test_stribeck_signals_and_parameters():
    block = stribeck_friction()
    assert block.input_labels == ["v"]
    assert block.output_labels == ["d"]
    assert block.nstates == 0
    assert block.params == {"friction.coulomb": 10.0, "friction.static": 15.0,
                            "friction.viscous": 0.0, "friction.v_stribeck": 5e-3,
                            "friction.v_s": 1e-3, "friction.shape": 2.0}
    assert block.pmctl_block.role == "disturbance"


@pytest.mark.parametrize("shape", [1.0, 2.0, 0.7])
@pytest.mark.parametrize("v", [-0.05, -4e-3, -2e-4, 0.0, 3e-4, 1e-3, 6e-3, 0.02, 0.3])
def test_stribeck_output_is_the_formula(v, shape):
    block = stribeck_friction(FC, FS, FV, v_stribeck=V_ST, v_s=1e-3, shape=shape)
    expected = stribeck_by_hand(v, shape=shape)
    assert block.output(0.0, [], [v])[0] == pytest.approx(expected, rel=1e-13, abs=1e-15)


def test_stribeck_peak_is_the_static_level_between_the_two_velocity_scales():
    # v_s << v << v_st: tanh(v / v_s) = 1 to 1e-43, exp(-(v / v_st)^2) = 1 - 1e-6
    block = stribeck_friction(FC, FS, 0.0, v_stribeck=1e-2, v_s=1e-7)
    v = 1e-5
    assert block.output(0.0, [], [v])[0] == pytest.approx(-FS, rel=1e-6)
    assert block.output(0.0, [], [-v])[0] == pytest.approx(FS, rel=1e-6)


@pytest.mark.parametrize("v", [0.05, 0.1, 0.5])
def test_stribeck_tends_to_coulomb_plus_viscous_at_high_speed(v):
    # v >= 10 v_st: the Stribeck term is below 5 exp(-100) N
    block = stribeck_friction(FC, FS, FV, v_stribeck=V_ST)
    assert block.output(0.0, [], [v])[0] == pytest.approx(-(FC + FV * v), rel=1e-15)


@pytest.mark.parametrize("v", [1e-4, 2e-3, 7e-3, 0.04])
def test_stribeck_is_odd(v):
    block = stribeck_friction(FC, FS, FV, shape=1.5)
    assert block.output(0.0, [], [-v])[0] == -block.output(0.0, [], [v])[0]


def test_stribeck_with_equal_levels_is_coulomb_friction():
    block = stribeck_friction(FC, FC, FV, v_s=2e-3)
    for v in (-0.01, 5e-4, 0.03):
        expected = -(FC * math.tanh(v / 2e-3) + FV * v)
        assert block.output(0.0, [], [v])[0] == pytest.approx(expected, rel=1e-14)


def test_stribeck_zero_friction_is_valid():
    block = stribeck_friction(0.0, 0.0, 0.0)
    for v in (-0.2, 0.0, 1e-3, 0.3):
        assert block.output(0.0, [], [v])[0] == 0.0


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"coulomb": -1.0}, r"friction.coulomb \(.*\) must be >= 0 N, got -1.0"),
    ({"static": 5.0}, r"friction.static .* must be >= friction.coulomb = 10 N, got 5.0"),
    ({"viscous": -0.1}, r"friction.viscous \(.*\) must be >= 0 N s/m"),
    ({"v_stribeck": 0.0}, r"friction.v_stribeck \(.*\) must be > 0 m/s"),
    ({"v_s": -1e-3}, r"friction.v_s \(.*\) must be > 0 m/s"),
    ({"shape": 0.0}, r"friction.shape \(.*\) must be > 0, got 0.0"),
    ({"static": float("nan")}, r"friction.static \(.*\) must be >= 0 N"),
])
def test_stribeck_rejects_non_physical_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        stribeck_friction(**kwargs)


def test_stribeck_run_time_override_is_checked_against_the_relation():
    loop = closed_loop("pbcndo", disturbance=stribeck_friction())
    with pytest.raises(ValueError, match=r"friction.static .* must be >= friction.coulomb"):
        simulate(loop, T=0.1, params={"friction.coulomb": 20.0})


# --- LuGre ----------------------------------------------------------------------------------

def lugre(**kwargs):
    return lugre_friction(**{"coulomb": FC, "static": FS, "viscous": FV, "v_stribeck": V_ST,
                             "sigma0": SIGMA0, **kwargs})


def test_lugre_signals_parameters_and_rest_state():
    block = lugre()
    assert block.input_labels == ["v"]
    assert block.output_labels == ["d"]
    assert block.state_labels == ["z"]
    info = block.pmctl_block
    assert info.role == "disturbance"
    assert info.feedthrough is True
    assert block.params["friction.sigma1"] == pytest.approx(2.0 * math.sqrt(SIGMA0 * 3.0),
                                                            rel=1e-15)
    assert lugre(sigma1=250.0).params["friction.sigma1"] == 250.0
    assert rest_state(block).tolist() == [0.0]
    assert rest_state(closed_loop("pbcndo", disturbance=block)).tolist() == pytest.approx(
        [0.008, 0.0, 0.0, 0.0], abs=1e-15)


@pytest.mark.parametrize(("z", "v"), [(0.0, 0.0), (1e-4, 0.0), (-5e-5, 0.002), (1.2e-4, -0.01),
                                      (3e-5, 0.04)])
def test_lugre_rhs_and_output_are_the_formula(z, v):
    sigma1 = 300.0
    block = lugre(sigma1=sigma1)
    z_dot = v - SIGMA0 * abs(v) * z / level(v)
    assert block.dynamics(0.0, [z], [v])[0] == pytest.approx(z_dot, rel=1e-13, abs=1e-18)
    force = SIGMA0 * z + sigma1 * z_dot + FV * v
    assert block.output(0.0, [z], [v])[0] == pytest.approx(-force, rel=1e-13, abs=1e-13)


@pytest.mark.parametrize("v", [-0.08, -0.006, -1e-3, 2e-4, 3e-3, 0.01, 0.05])
def test_lugre_steady_state_is_the_stribeck_curve_pointwise(v):
    block = lugre()
    z_ss = level(v) * math.copysign(1.0, v) / SIGMA0
    assert block.dynamics(0.0, [z_ss], [v])[0] == pytest.approx(0.0, abs=1e-15)
    assert block.output(0.0, [z_ss], [v])[0] == pytest.approx(-curve(v), rel=1e-12)
    # and equals the static Stribeck block once its tanh has saturated (|v| >> v_s)
    static = stribeck_friction(FC, FS, FV, v_stribeck=V_ST, v_s=1e-9)
    assert block.output(0.0, [z_ss], [v])[0] == pytest.approx(
        static.output(0.0, [], [v])[0], rel=1e-12)


@pytest.mark.parametrize("v", [0.01, -0.003, 0.05, -0.02])
def test_lugre_driven_at_constant_velocity_settles_on_the_stribeck_curve(v):
    block = lugre()
    tau = level(v) / (SIGMA0 * abs(v))            # time constant of z at constant v
    T = 40.0 * tau
    resp = simulate(block, T=T, dt=T / 200, inputs=v, rtol=1e-10, atol=1e-15)
    assert signal(resp, "z")[0] == 0.0             # starts from the rest state
    assert signal(resp, "z")[-1] == pytest.approx(level(v) * math.copysign(1, v) / SIGMA0,
                                                  rel=1e-6)
    assert signal(resp, "d")[-1] == pytest.approx(-curve(v), rel=1e-6)
    # first-order approach from z = 0, z(t) = (1 - exp(-t / tau)) z_ss: at constant v, g is
    # constant and z' = v - sigma0 |v| z / g is linear in z
    k = np.searchsorted(resp.time, tau)
    z_ss = level(v) * math.copysign(1, v) / SIGMA0
    assert signal(resp, "z")[k] == pytest.approx(
        z_ss * (1 - math.exp(-resp.time[k] / tau)), rel=1e-6)


@pytest.mark.parametrize(("z", "v"), [(0.0, 3e-3), (4e-5, -0.01), (-1e-4, 0.002),
                                      (1.5e-4, 0.06)])
def test_lugre_is_odd(z, v):
    block = lugre()
    assert block.dynamics(0.0, [-z], [-v])[0] == -block.dynamics(0.0, [z], [v])[0]
    assert block.output(0.0, [-z], [-v])[0] == -block.output(0.0, [z], [v])[0]


def _velocity_profile(t):
    """A bounded velocity with reversals, slow passages and fast sliding [m/s]."""
    return 0.03 * np.sin(2 * np.pi * t) + 0.01 * np.sin(7.0 * t) + 0.002 * np.cos(31.0 * t)


@pytest.mark.parametrize("z0", [0.0, FS / SIGMA0, -FS / SIGMA0])
def test_lugre_deflection_stays_within_the_static_level(z0):
    block = lugre()
    t = np.linspace(0.0, 3.0, 3001)
    v = _velocity_profile(t)
    up = simulate(block, T=3.0, dt=1e-3, inputs=v, x0=[z0])
    down = simulate(block, T=3.0, dt=1e-3, inputs=-v, x0=[-z0])
    z = signal(up, "z")
    assert np.max(np.abs(z)) <= FS / SIGMA0 * (1 + 1e-9)
    assert np.max(np.abs(z)) > 0.6 * FS / SIGMA0          # the bound is nearly reached
    # odd symmetry of the whole trajectory
    np.testing.assert_allclose(signal(down, "z"), -z, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"static": 5.0}, r"friction.static .* must be >= friction.coulomb = 10 N, got 5.0"),
    ({"coulomb": 0.0}, r"friction.coulomb \(.*\) must be > 0 N, got 0.0"),
    ({"coulomb": -2.0}, r"friction.coulomb \(.*\) must be > 0 N"),
    ({"viscous": -1.0}, r"friction.viscous \(.*\) must be >= 0 N s/m"),
    ({"v_stribeck": -5e-3}, r"friction.v_stribeck \(.*\) must be > 0 m/s"),
    ({"sigma0": 0.0}, r"friction.sigma0 \(.*\) must be > 0 N/m, got 0.0"),
    ({"sigma0": -1e5, "sigma1": 100.0}, r"friction.sigma0 \(.*\) must be > 0 N/m"),
    ({"sigma1": -1.0}, r"friction.sigma1 \(.*\) must be >= 0 N s/m, got -1.0"),
    ({"shape": -2.0}, r"friction.shape \(.*\) must be > 0"),
])
def test_lugre_rejects_non_physical_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        lugre(**kwargs)


def test_lugre_parameter_names_follow_the_block_name():
    block = lugre_friction(name="bearing")
    assert set(block.params) == {f"bearing.{k}" for k in ("coulomb", "static", "viscous",
                                                           "v_stribeck", "sigma0", "sigma1",
                                                           "shape")}
    with pytest.raises(ValueError, match=r"bearing.static .* must be >= bearing.coulomb"):
        lugre_friction(static=1.0, name="bearing")


# --- in a loop ------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [lugre_friction, stribeck_friction])
def test_friction_models_in_the_paper_loop_match_both_engines(make):
    loop = closed_loop("pbcndo", disturbance=make())
    fast = simulate(loop, T=2.0)
    reference = simulate(loop, T=2.0, engine="python-control")
    assert np.all(np.isfinite(fast.outputs))
    assert np.all(np.isfinite(fast.states))
    np.testing.assert_allclose(signal(fast, "x"), signal(reference, "x"), rtol=0, atol=1e-9)
    # the observer estimates the friction the plant sees, 5 ms behind: after the start-up
    # transient, |d - d_hat| stays well below the 15 N peak
    late = fast.time > 0.5
    assert np.max(np.abs(signal(fast, "d") - signal(fast, "d_hat"))[late]) < 0.5 * FS
    assert np.max(np.abs(signal(fast, "e"))) < 5e-3


def _mass_on_friction(disturbance):
    """Plant C driven by an external pressure, with the friction block listed first.

    With the friction block before the plant, the fast engine evaluates the blocks in
    the order the feedthrough declarations give, not in list order: a block that said
    its output does not depend on v would read v before the plant has written it.
    """
    return ct.interconnect([disturbance, muscle_plant("C", M=3.0)], inplist=["plant.P"],
                           inputs=["P"], outlist=["plant.x", "plant.v", "friction.d"],
                           outputs=["x", "v", "d"], name="rig")


def test_lugre_stiction_holds_the_mass_short_of_its_spring_equilibrium():
    P, C = 300e3, TABLE1["C"]
    K = C["Kn0"] + C["Kn1"] * P                      # P > P*: the Kn line
    x_eq = (C["F0"] + C["F1"] * P - 3.0 * G) / K
    rig = _mass_on_friction(lugre())
    fast = simulate(rig, T=2.0, inputs=P, x0=[0.0, 0.0, 0.0])
    reference = simulate(rig, T=2.0, inputs=P, x0=[0.0, 0.0, 0.0], engine="python-control")
    np.testing.assert_allclose(signal(fast, "x"), signal(reference, "x"), rtol=0, atol=1e-9)
    x, v, d = (signal(fast, name)[-1] for name in ("x", "v", "d"))
    # at rest: the friction balances the net muscle force, below the breakaway level
    assert v == pytest.approx(0.0, abs=1e-8)
    assert d == pytest.approx(-(C["F0"] + C["F1"] * P - K * x - 3.0 * G), abs=1e-5)
    assert abs(d) < FS
    assert abs(x - x_eq) > 1e-3                      # stuck, not creeping to equilibrium
    assert signal(fast, "x")[100] == pytest.approx(x, abs=1e-9)
    # the smoothed Coulomb model has no stiction: the mass is still moving after 2 s
    creep = simulate(_mass_on_friction(friction(FC, FV)), T=2.0, inputs=P, x0=[0.0, 0.0])
    assert abs(signal(creep, "v")[-1]) > 1e-5


def test_lugre_force_in_the_loop_is_the_block_output_of_the_loop_states():
    loop = closed_loop("pbcndo", disturbance=lugre())
    resp = simulate(loop, T=1.0)
    block = lugre()
    z, v = signal(resp, "friction_z"), signal(resp, "v")
    expected = [block.output(0.0, [zk], [vk])[0] for zk, vk in zip(z, v, strict=True)]
    np.testing.assert_allclose(signal(resp, "d"), expected, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(z)) <= FS / SIGMA0 * (1 + 1e-9)


def test_lugre_loop_in_a_batch_matches_single_runs():
    loop = closed_loop("pbcndo", disturbance=lugre_friction())
    statics = np.array([10.0, 15.0, 25.0])
    batch = simulate_batch(loop, {"friction.static": statics}, T=1.0, rtol=1e-7, atol=1e-10,
                           max_step=0.01)
    for k, static in enumerate(statics):
        single = simulate(loop, T=1.0, params={"friction.static": static})
        np.testing.assert_allclose(batch.signal("x")[k], signal(single, "x"), rtol=0,
                                   atol=1e-7)


# --- arrays ---------------------------------------------------------------------------------

VELOCITIES = np.array([-0.04, -2e-3, 0.0, 7e-4, 0.02])
DEFLECTIONS = np.array([-1e-4, 3e-5, 8e-5, 0.0, 1.4e-4])


def test_stribeck_output_on_arrays_equals_scalar_calls():
    block = stribeck_friction(FC, FS, FV, shape=1.5)
    params = block.params
    stacked = block.outfcn(0.0, np.zeros((0, 5)), VELOCITIES[None, :], params)
    assert stacked.shape == (1, 5)
    single = [block.outfcn(0.0, np.zeros(0), np.array([v]), params)[0] for v in VELOCITIES]
    # math.tanh for floats and np.tanh for arrays may differ in the last bit
    np.testing.assert_allclose(stacked[0], single, rtol=1e-15, atol=1e-20)


def test_lugre_functions_on_arrays_equal_scalar_calls():
    block = lugre()
    params = block.params
    for fcn in (block.updfcn, block.outfcn):
        stacked = fcn(0.0, DEFLECTIONS[None, :], VELOCITIES[None, :], params)
        assert stacked.shape == (1, 5)
        single = [fcn(0.0, np.array([z]), np.array([v]), params)[0]
                  for z, v in zip(DEFLECTIONS, VELOCITIES, strict=True)]
        np.testing.assert_allclose(stacked[0], single, rtol=1e-15, atol=1e-20)


def test_lugre_functions_with_per_member_parameters_equal_scalar_calls():
    block = lugre()
    statics = np.array([10.0, 12.0, 15.0, 20.0, 30.0])
    sigma0s = np.array([5e4, 1e5, 1e5, 2e5, 1e6])
    stacked_params = {**block.params, "friction.static": statics, "friction.sigma0": sigma0s}
    block.pmctl_block.validate(stacked_params)
    for fcn in (block.updfcn, block.outfcn):
        stacked = fcn(0.0, DEFLECTIONS[None, :], VELOCITIES[None, :], stacked_params)
        single = [fcn(0.0, np.array([z]), np.array([v]),
                      {**block.params, "friction.static": float(s), "friction.sigma0": float(k)})[0]
                  for z, v, s, k in zip(DEFLECTIONS, VELOCITIES, statics, sigma0s, strict=True)]
        np.testing.assert_allclose(stacked[0], single, rtol=1e-15, atol=1e-20)


def test_relation_check_names_the_failing_member():
    block = lugre()
    params = {**block.params, "friction.static": np.array([15.0, 9.0, 12.0])}
    with pytest.raises(ValueError, match=r"friction.static .* got 9.0 for member 1"):
        block.pmctl_block.validate(params)
