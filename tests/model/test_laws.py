import numpy as np
import pytest
from conftest import muscle_force_by_hand

from pmctl import TABLE1, spring_breakpoint
from pmctl.model.laws import (
    damping_coefficients,
    inflation_weight,
    net_force_of_terms,
    net_muscle_force,
    pressure_for_net_force,
    pressure_terms,
    spring_coefficients,
)

C = TABLE1["C"]
P_STAR = spring_breakpoint(C)


def test_spring_branch_below_and_above_breakpoint():
    assert spring_coefficients(P_STAR - 1.0, C) == (C["Km0"], C["Km1"])
    assert spring_coefficients(P_STAR + 1.0, C) == (C["Kn0"], C["Kn1"])
    K0, K1 = spring_coefficients(np.array([100e3, 300e3]), C)
    assert K0.tolist() == [C["Km0"], C["Kn0"]]
    assert K1.tolist() == [C["Km1"], C["Kn1"]]


def test_spring_law_is_continuous_at_breakpoint():
    below = spring_coefficients(P_STAR * (1 - 1e-12), C)
    above = spring_coefficients(P_STAR, C)
    assert below[0] + below[1] * P_STAR == pytest.approx(above[0] + above[1] * P_STAR, rel=1e-9)


def test_damping_blend_limits():
    inflate = damping_coefficients(1.0, C)          # 1 m/s >> v_blend
    deflate = damping_coefficients(-1.0, C)
    middle = damping_coefficients(0.0, C)
    assert inflate == pytest.approx((C["B0i"], C["B1i"]))
    assert deflate == pytest.approx((C["B0d"], C["B1d"]))
    assert middle == pytest.approx(((C["B0i"] + C["B0d"]) / 2, (C["B1i"] + C["B1d"]) / 2))
    assert damping_coefficients(-1.0, C, "inflation") == (C["B0i"], C["B1i"])
    assert damping_coefficients(1.0, C, "deflation") == (C["B0d"], C["B1d"])
    with pytest.raises(ValueError, match="damping rule must be one of"):
        damping_coefficients(0.0, C, "sideways")


@pytest.mark.parametrize(("P", "x", "v"), [(180e3, 0.005, 0.01), (300e3, 0.03, -0.02),
                                           (250e3, 0.02, 0.0)])
def test_net_force_matches_eq12_written_out(P, x, v):
    w = 0.5 * (1 + np.tanh(v / 1e-3))
    assert net_muscle_force(P, x, v, C) == pytest.approx(muscle_force_by_hand(P, x, v, C, w),
                                                         rel=1e-12)


@pytest.mark.parametrize("force", [0.0, 20.0, 60.0, 120.0, 200.0])
@pytest.mark.parametrize(("x", "v"), [(0.01, 0.0), (0.03, 0.02), (0.035, -0.01)])
def test_pressure_for_net_force_inverts_the_force_law(force, x, v):
    P, H1 = pressure_for_net_force(force, x, v, C)
    assert net_muscle_force(P, x, v, C) == pytest.approx(force, abs=1e-9)
    _, K1 = spring_coefficients(P, C)
    B1 = damping_coefficients(v, C)[1]
    assert H1 == pytest.approx(C["F1"] - B1 * v - K1 * x, rel=1e-12)


def test_pressure_for_net_force_rejects_nonpositive_h1():
    # above P*, H1 = F1 - Kn1 x is zero at x = F1 / Kn1 = 83.9 mm
    with pytest.raises(ValueError, match=r"H1 = F1 - B1 v - K1 x .* must stay > 0"):
        pressure_for_net_force(300.0, 0.1, 0.0, C)


# A one-range spring law (Km = Kn) and pressure-independent damping (B1 = 0), at a scale
# that is not Table 1's: every function must accept them.
ONE_RANGE = {"F0": -400.0, "F1": 2.5e-3, "Km0": 8e3, "Km1": 1e-2, "Kn0": 8e3, "Kn1": 1e-2,
             "B0i": 150.0, "B1i": 0.0, "B0d": 90.0, "B1d": 0.0}


def test_one_range_spring_law_has_no_breakpoint():
    assert spring_breakpoint(ONE_RANGE) == np.inf
    for P in (0.0, 300e3, 1e6):
        assert spring_coefficients(P, ONE_RANGE) == (8e3, 1e-2)


def test_two_distinct_parallel_spring_lines_are_rejected():
    with pytest.raises(ValueError, match="Km1 and Kn1 must differ unless"):
        spring_breakpoint({**ONE_RANGE, "Kn0": 7e3})


@pytest.mark.parametrize("force", [-100.0, 0.0, 500.0, 2000.0])
@pytest.mark.parametrize(("x", "v"), [(0.0, 0.0), (0.04, 0.05), (0.08, -0.02)])
def test_pressure_for_net_force_one_range_closed_form(force, x, v):
    P, H1 = pressure_for_net_force(force, x, v, ONE_RANGE)
    w = 0.5 * (1 + np.tanh(v / 1e-3))
    B0 = w * 150.0 + (1 - w) * 90.0
    # F0 + F1 P - B0 v - (K0 + K1 P) x = force, solved by hand for the single line
    assert H1 == pytest.approx(2.5e-3 - 1e-2 * x, rel=1e-12)
    assert P == pytest.approx((force + 400.0 + B0 * v + 8e3 * x) / (2.5e-3 - 1e-2 * x), rel=1e-12)


def test_one_range_and_table1_members_in_one_batch():
    stacked = {k: np.array([ONE_RANGE[k], C[k]]) for k in C}
    assert np.all(spring_breakpoint(stacked) == [np.inf, P_STAR])
    force, x, v = np.array([300.0, 30.0]), np.array([0.03, 0.02]), np.zeros(2)
    P, _ = pressure_for_net_force(force, x, v, stacked)
    for member, coeffs in enumerate((ONE_RANGE, C)):
        assert P[member] == pytest.approx(pressure_for_net_force(force[member], x[member], 0.0,
                                                                 coeffs)[0], rel=1e-12)


def test_blocks_accept_a_one_range_muscle():
    from pmctl import muscle_plant, ndo, pbc_controller  # noqa: PLC0415

    M, g, x = 40.0, 9.81, 0.05
    P, _ = pressure_for_net_force(M * g, x, 0.0, ONE_RANGE)
    plant = muscle_plant(ONE_RANGE, M=M)
    assert plant.dynamics(0.0, [x, 0.0], [P, 0.0]) == pytest.approx([0.0, 0.0], abs=1e-12)
    pbc = pbc_controller(ONE_RANGE, M=M, P_max=1e6)
    assert pbc.output(0.0, [], [x, 0.0, x, 0.0, 0.0, 0.0])[0] == pytest.approx(P, rel=1e-12)
    assert ndo(ONE_RANGE, M=M).output(0.0, [7.0], [x, 0.0, x, 0.0, 0.0, P])[0] == 7.0


def test_the_force_from_pressure_terms_is_eq12_written_out():
    # the replay's split of the force (pressure terms once per step, the motion's part at
    # each stage) against eq. 12-16 term by term, on both spring branches and both damping
    # laws; the velocity rule's weight is (1 + tanh(v / v_blend)) / 2
    rng = np.random.default_rng(0)
    P = rng.uniform(100e3, 600e3, 400)
    x, v = rng.uniform(0.0, 0.03, 400), rng.uniform(-0.2, 0.2, 400)
    assert (P < P_STAR).any()
    assert (P > P_STAR).any()
    w = inflation_weight(v, "velocity", 5e-3)
    np.testing.assert_allclose(w, 0.5 * (1.0 + np.tanh(v / 5e-3)), rtol=1e-15)
    got = net_force_of_terms(pressure_terms(P, C), x, v, w)
    expected = [muscle_force_by_hand(*point, C, weight)
                for *point, weight in zip(P, x, v, w, strict=True)]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    for rule, weight in (("inflation", 1.0), ("deflation", 0.0)):
        assert inflation_weight(v, rule) == weight
        np.testing.assert_allclose(net_force_of_terms(pressure_terms(P, C), x, v, weight),
                                   net_muscle_force(P, x, v, C, rule=rule), rtol=1e-12,
                                   atol=1e-9)
    with pytest.raises(ValueError, match="damping rule must be one of"):
        inflation_weight(v, "sometimes")
