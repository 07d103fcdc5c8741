"""The linearised sampled-loop check against closed forms and against the sampled engine.

The closed forms use a muscle whose net force has no x or v dependence (F0 = 0, F1 > 0, every
damping and spring coefficient 0): the plant is then the double integrator M x'' = F1 P, the
PBC and PID are affine in their inputs, and the loop's sampled map is known exactly. With
a = F1 / M and P held over a period T, the plant steps as

    x+ = x + T v + (T^2 / 2) a P,    v+ = v + T a P                            (ZOH)

and deviations from the reference obey the same map (the reference is exogenous).
"""

import math
import re
import warnings

import numpy as np
import pytest
import scipy.linalg
from conftest import constant_force, constant_reference

from pmctl import (
    COEFFICIENT_KEYS,
    SampledStability,
    SamplingMarginWarning,
    check_sampled_stability,
    closed_loop,
    friction,
    ndo,
    pbc_controller,
    pid_controller,
    pressure_valve,
    sampled_stability,
    simulate_sampled,
)
from pmctl.blocks._block import BlockInfo, make_block
from pmctl.blocks.stability import _expm
from pmctl.model.laws import pressure_for_net_force

M, F1 = 3.0, 1e-4                                   # kg, N/Pa
#: The double-integrator muscle: F = F1 P whatever x and v.
FREE = {**dict.fromkeys(COEFFICIENT_KEYS, 0.0), "F1": F1}


def _sorted(values):
    values = np.asarray(values, dtype=complex)
    return values[np.lexsort((values.imag, values.real))]


def _largest_stable(matrix, lo=1e-5, hi=1.0):
    """The stability limit of a closed-form map ``matrix(T)``: first unstable T on a log grid,
    then bisection (the same definition as the code's, computed on the closed form)."""
    grid = np.logspace(math.log10(lo), math.log10(hi), 2001)
    radius = [np.max(np.abs(np.linalg.eigvals(matrix(T)))) for T in grid]
    first = int(np.argmax(np.array(radius) > 1.0 + 1e-9))
    assert first > 0
    lo, hi = grid[first - 1], grid[first]
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if np.max(np.abs(np.linalg.eigvals(matrix(mid)))) > 1 + 1e-9 \
            else (mid, hi)
    return lo


@pytest.mark.parametrize(("lam", "slope", "k", "Ts"), [(50.0, 1.0, 1.0, 0.02),
                                                       (0.0, 1.0, 100.0, 0.03)])
def test_pbc_on_a_double_integrator_has_the_closed_form_map(lam, slope, k, Ts):
    """PBC without observer: state feedback of a held force on the double integrator.

    The law asks the net force M (a_ref - slope e' + g) - k e - lam (e' + slope e), so the
    held acceleration of a deviation is -(kp' e + kd' e') with kp' = (k + lam slope) / M and
    kd' = (M slope + lam) / M; the ZOH map [[1 - T^2 kp'/2, T - T^2 kd'/2], [-T kp',
    1 - T kd']] has the characteristic polynomial
    z^2 - (2 - T kd' - T^2 kp' / 2) z + (1 - T kd' + T^2 kp' / 2). Jury's conditions give
    the limit: p(1) = T^2 kp' > 0 always, p(-1) = 4 - 2 T kd' > 0 (a real pole leaves
    through -1 at T = 2 / kd') and det = 1 - T kd' + T^2 kp' / 2 < 1 (a complex pair leaves
    at T = 2 kd' / kp'), so the largest stable T is min(2 M / kd, 2 kd / kp): 6/53 s = 113 ms
    for the defaults (lam = 50), 2 * 3 / 100 = 60 ms for lam = 0, k = 100 (the complex pair).
    """
    pbc = pbc_controller(FREE, M=M, eta_gain=lam, slope=slope, stiffness=k)
    result = sampled_stability(pbc, Ts=Ts)
    kp, kd = (k + lam * slope) / M, (M * slope + lam) / M
    tr, det = 2 - Ts * kd - Ts**2 * kp / 2, 1 - Ts * kd + Ts**2 * kp / 2
    np.testing.assert_allclose(_sorted(result.eigenvalues), _sorted(np.roots([1, -tr, det])),
                               atol=1e-6)
    limit = min(2 / kd, 2 * kd / kp)
    assert result.largest_stable_Ts == pytest.approx(limit, rel=0.01)
    assert result.largest_stable_Ts <= limit
    assert result.stable
    assert len(result.points) == 16
    assert result.skipped == ()


def _pbcndo_matrix(T, phi, lam=50.0, c1=1.0, c2=600.0):
    """PBC + NDO on the double integrator, in (e, e', z).

    The NDO (eq. 50) has d_hat = z + c1 e + c2 (e' + e) and
    z' = -c1 e' - (c2 / M) (F(P) - M (g + a_ref) + M e' + d_hat); the PBC's F(P) holds
    -d_hat, so F(P) - M (g + a_ref) + M e' + d_hat = -kp e - (kd - M) e' (kp = 1 + lam,
    kd = M + lam): z' = (c2 / M) kp e + ((c2 / M)(kd - M) - c1) e', independent of z. The
    held acceleration is -(kp e + kd e' + d_hat) / M = -((kp + c1 + c2) e + (kd + c2) e' + z)
    / M, and z steps by T phi z'(t_k), phi = 1 for Euler, (1 - exp(-g)) / g with g = c2 T / M
    for the ZOH step.
    """
    kp, kd = 1.0 + lam, M + lam
    acc = -np.array([kp + c1 + c2, kd + c2, 1.0]) / M
    rate = np.array([c2 / M * kp, c2 / M * (kd - M) - c1, 0.0])
    return np.array([[1, T, 0] + T**2 / 2 * acc, [0, 1, 0] + T * acc, [0, 0, 1] + T * phi * rate])


@pytest.mark.parametrize("discretisation", ["euler", "zoh"])
def test_pbcndo_on_a_double_integrator_has_the_closed_form_map(discretisation):
    """Eigenvalues of the closed-form map of :func:`_pbcndo_matrix`, and its limit.

    In (e, e', d_hat) with Euler the estimate obeys d_hat+ = (1 - g - c alpha) d_hat + (terms in
    e, e'), g = c2 T / M, c = c1 + c2, alpha = T^2 / (2 M): the c2 (e' + e) part of d_hat sees
    the plant react to the held -d_hat within the period. That pole reaches -1 at
    T = (-c2 + sqrt(c2^2 + 4 c M)) / c = 9.95 ms, near 2 M / c2 = 10 ms, while the loop
    without observer is stable to 113 ms. The ZOH factor scales z's step, but z' does not
    depend on z, so it does not remove that pole: the limit moves, it stays near 10 ms.
    """
    pbc, observer = pbc_controller(FREE, M=M), ndo(FREE, M=M, discretisation=discretisation)
    phi = (lambda T: 1.0) if discretisation == "euler" else (
        lambda T: -math.expm1(-600.0 * T / M) / (600.0 * T / M))
    for Ts in (0.002, 0.009, 0.02):
        result = sampled_stability(pbc, observer, Ts=Ts)
        expected = np.linalg.eigvals(_pbcndo_matrix(Ts, phi(Ts)))
        np.testing.assert_allclose(_sorted(result.eigenvalues), _sorted(expected), atol=1e-6)
        assert result.stable == (np.max(np.abs(expected)) < 1.0)
    limit = _largest_stable(lambda T: _pbcndo_matrix(T, phi(T)), lo=1e-3, hi=0.1)
    assert result.largest_stable_Ts == pytest.approx(limit, rel=0.01)
    if discretisation == "euler":
        c = 601.0
        assert limit == pytest.approx((-600 + math.sqrt(600**2 + 4 * c * M)) / c, rel=0.002)


def _pid_polynomial(T, kp, ki, kd):
    """Characteristic polynomial of the PID on the double integrator, in z (highest first).

    With p = a kp, d = a kd, q = a ki and the integrator i+ = i - T x (Euler, no
    anti-windup inside the limits), det(zI - A) expanded along the integrator's row is, in
    w = z - 1, w^3 + (T d + T^2 p / 2) w^2 + T^2 p w + q T^3 (w + 2) / 2.
    """
    a = F1 / M
    p, d, q = a * kp, a * kd, a * ki
    in_w = np.polynomial.Polynomial([q * T**3, T**2 * p + q * T**3 / 2, T * d + T**2 * p / 2,
                                     1.0])
    return in_w(np.polynomial.Polynomial([-1.0, 1.0])).coef[::-1]


@pytest.mark.parametrize("Ts", [0.001, 0.004, 0.01])
def test_pid_on_a_double_integrator_has_the_closed_form_polynomial(Ts):
    """Roots of :func:`_pid_polynomial` with the tuned gains; the integrator is trimmed to P*."""
    gains = {"kp": 3.44485e7, "ki": 7.15503e8, "kd": 7.48927e5}
    result = sampled_stability(pid_controller(**gains, coeffs=FREE, M=M), Ts=Ts)
    roots = np.roots(_pid_polynomial(Ts, **gains))
    np.testing.assert_allclose(_sorted(result.eigenvalues), _sorted(roots), atol=1e-6)

    def companion(T):
        return np.diag(np.ones(2), -1) - np.vstack([_pid_polynomial(T, **gains)[1:],
                                                     np.zeros((2, 3))])

    assert result.largest_stable_Ts == pytest.approx(_largest_stable(companion), rel=0.01)


def test_a_state_nothing_feeds_back_sits_at_one_and_is_stable():
    """With ki = 0 the integrator's row is i+ = i - T x and nothing reads i: an eigenvalue
    exactly 1, which the tolerance of 1e-9 keeps stable; the others are the PD's closed form
    (the PBC's polynomial with kp' = a kp, kd' = a kd)."""
    result = sampled_stability(pid_controller(3e7, 0.0, 7e5, coeffs=FREE, M=M), Ts=0.002)
    assert result.stable
    assert result.spectral_radius == pytest.approx(1.0, abs=1e-12)
    a, T = F1 / M, 0.002
    kp, kd = a * 3e7, a * 7e5
    pd = np.roots([1, -(2 - T * kd - T**2 * kp / 2), 1 - T * kd + T**2 * kp / 2])
    np.testing.assert_allclose(_sorted(result.eigenvalues), _sorted([*pd, 1.0]), atol=1e-9)


@pytest.mark.parametrize(("c2", "rel"), [(600.0, 0.005), (300.0, 0.02)])
def test_euler_ndo_limits_the_muscle_loop_near_2_m_over_c2(c2, rel):
    """On the muscle (Table 1's C) the Euler NDO's pole limits the loop, as on the double
    integrator: the largest stable Ts is near T* = (-c2 + sqrt(c2^2 + 4 c M)) / c, c = c1 + c2
    (9.95 ms, 19.8 ms; the muscle's spring couples a little more at the longer period), so
    within 1 % of 2 M / c2 = 10 ms for the defaults; the eigenvalue that leaves is real and
    passes -1; the PBC alone is stable to periods several times longer."""
    observer = ndo(c2=c2, discretisation="euler")
    result = sampled_stability(pbc_controller(), observer, Ts=0.001)
    c = 1.0 + c2
    assert result.largest_stable_Ts == pytest.approx((-c2 + math.sqrt(c2**2 + 4 * c * M)) / c,
                                                     rel=rel)
    if c2 == 600.0:
        assert result.largest_stable_Ts == pytest.approx(2 * M / c2, rel=0.01)
    beyond = sampled_stability(pbc_controller(), observer, Ts=1.03 * 2 * M / c2)
    leaving = beyond.eigenvalues[0]
    assert not beyond.stable
    assert leaving.imag == 0.0
    assert -1.2 < leaving.real < -1.0
    assert sampled_stability(closed_loop("pbc"), Ts=0.001).largest_stable_Ts > 3 * 2 * M / c2


def test_default_pbcndo_refuses_20_ms_with_either_discretisation():
    """Euler: spectral radius about abs(1 - c2 Ts / M) = 3 at 20 ms. The default ZOH
    step does not help (see the double-integrator case): z' does not depend on z in the loop,
    so the estimate's pole stays near 1 - c2 Ts / M. Both are stable at 5 ms."""
    for discretisation in ("euler", "zoh"):
        loop = closed_loop(pbc_controller(), observer=ndo(discretisation=discretisation))
        refused = sampled_stability(loop, Ts=0.02)
        assert not refused.stable
        assert 2.5 < refused.spectral_radius < 3.5
        assert sampled_stability(loop, Ts=0.005).stable


def _engine_map(loop, X, Ts, steps):
    """The sampled engine's one-period map at X, by central differences of one-sample runs
    (steps: per state, large enough that the solver's tolerance does not show)."""
    columns = []
    for i, h in enumerate(steps):
        runs = []
        for sign in (1.0, -1.0):
            x0 = X.copy()
            x0[i] += sign * h
            runs.append(simulate_sampled(loop, T=Ts, Ts=Ts, x0=x0, engine="python").states[:, 1])
        columns.append((runs[0] - runs[1]) / (2 * h))
    return np.array(columns).T


@pytest.mark.parametrize("valve", [None, 0.03])
def test_the_map_is_the_sampled_engines(valve):
    """At rest on a constant reference (an equilibrium, so no frozen-point approximation),
    the linearised map's eigenvalues equal those of simulate_sampled's own one-period map;
    with a valve the observer reads the valve's pressure, as closed_loop wires it."""
    x_ref, Ts = 0.023, 0.002
    loop = closed_loop("pbcndo", reference=constant_reference(x_ref), disturbance=friction(0.0),
                       valve=None if valve is None else pressure_valve(valve))
    result = sampled_stability(loop, Ts=Ts, points=1)
    plant = next(b for b in loop.syslist if b.name == "plant")
    P = pressure_for_net_force(M * 9.81, x_ref, 0.0, plant.pmctl_block.local(loop.params))[0]
    rest = {"plant_x": x_ref, "plant_v": 0.0, "valve_P": P, "ndo_z": 0.0}   # z = 0: d_hat = 0
    step = {"plant_x": 1e-3 * x_ref, "plant_v": 1e-5, "valve_P": 1e-3 * P, "ndo_z": 1e-2}
    X = np.array([rest[label] for label in loop.state_labels])
    engine = _engine_map(loop, X, Ts, [step[label] for label in loop.state_labels])
    np.testing.assert_allclose(_sorted(result.eigenvalues), _sorted(np.linalg.eigvals(engine)),
                               atol=1e-6)


def test_saturated_points_are_skipped():
    """On the double integrator P* = M (g + a_ref) / F1 with a_ref = -A w^2 sin(w (t - 1)):
    with P_max just above M g / F1 the points where a_ref > 0 are saturated, and with P_max
    below M g (1 - A w^2 / g) / F1 all of them are."""
    P_max = M * 9.81 / F1 * (1 + 1e-6)
    result = sampled_stability(pbc_controller(FREE, M=M, P_max=P_max), Ts=0.01)
    w = math.pi / 2
    times = 4.0 * np.arange(16) / 16
    a_ref = -0.015 * w**2 * np.sin(w * (times - 1.0))
    assert result.skipped == pytest.approx(tuple(times[a_ref > 9.81e-6]))
    assert result.points == pytest.approx(tuple(times[a_ref <= 9.81e-6]))
    nothing = sampled_stability(pbc_controller(FREE, M=M, P_max=1e5), Ts=0.01)
    assert nothing.points == ()
    assert len(nothing.skipped) == 16
    assert math.isnan(nothing.spectral_radius)
    assert nothing.stable
    assert "no unsaturated point" in nothing.describe()


def test_check_raises_warns_or_is_silent():
    """Euler NDO on the muscle, limit 2 M / c2 = 10 ms: 20 ms is refused with Ts, the
    spectral radius, the time and the limit in the message; 6 ms (a margin below 2) warns;
    2 ms (a margin of 5) is silent; warn_margin = 0.1 makes 2 ms warn."""
    pbc, observer = pbc_controller(), ndo(discretisation="euler")
    with pytest.raises(ValueError, match=r"^sample period Ts = 0.02 s is unstable for the loop "
                       r"'pbcndo': spectral radius (\S+) of the linearised sampled loop \(at "
                       r"t = (\S+) s along the reference\); the largest stable Ts at these "
                       r"gains is (\S+) s$") as error:
        check_sampled_stability(pbc, observer, Ts=0.02)
    radius, _, limit = (float(v) for v in re.search(
        r"radius (\S+) .* t = (\S+) s .* is (\S+) s$", str(error.value)).groups())
    assert radius > 2.5
    assert limit == pytest.approx(0.01, rel=0.01)
    with pytest.warns(SamplingMarginWarning, match=r"Ts = 0.006 s .* within a factor 2"):
        check_sampled_stability(pbc, observer, Ts=0.006)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = check_sampled_stability(pbc, observer, Ts=0.002)
    assert isinstance(result, SampledStability)
    assert result.margin == pytest.approx(0.2, rel=0.02)
    with pytest.warns(SamplingMarginWarning):
        check_sampled_stability(pbc, observer, Ts=0.002, warn_margin=0.1)
    with pytest.raises(ValueError, match="warn_margin"):
        check_sampled_stability(pbc, observer, Ts=0.002, warn_margin=0.0)


def test_describe_names_ts_radius_and_limit():
    result = sampled_stability(closed_loop("pbc"), Ts=0.01)
    text = result.describe()
    assert text.startswith("loop 'loop', Ts = 0.01 s: spectral radius ")
    assert f"{result.spectral_radius:.3g}" in text
    assert text.endswith(f"largest stable Ts {result.largest_stable_Ts:.3g} s")


def test_loops_it_cannot_analyse_are_refused_naming_the_block():
    with pytest.raises(ValueError, match="at block 'load': it is not a pmctl block"):
        sampled_stability(closed_loop("pbc", disturbance=constant_force(0.0)), Ts=0.01)
    estimator = make_block(None, lambda t, x, u, p: np.array([0.0]),
                           info=BlockInfo(name="kf", role="estimator"), defaults={},
                           inputs=["x"], outputs=["d_hat"])
    with pytest.raises(ValueError, match="at block 'kf': its role 'estimator' is none of"):
        sampled_stability(closed_loop(pbc_controller(), observer=estimator), Ts=0.01)
    with pytest.raises(ValueError, match="either a loop or a controller block"):
        sampled_stability(closed_loop("pbc"), ndo(), Ts=0.01)
    with pytest.raises(ValueError, match="pmctl controller block"):
        sampled_stability(ndo(), Ts=0.01)
    with pytest.raises(ValueError, match="sample period Ts must be"):
        sampled_stability(closed_loop("pbc"), Ts=0.0)
    with pytest.raises(ValueError, match="points must be an integer"):
        sampled_stability(closed_loop("pbc"), Ts=0.01, points=0)
    with pytest.raises(ValueError, match=r"unknown parameter 'pbc\.gain'"):
        sampled_stability(pbc_controller(), Ts=0.01, params={"pbc.gain": 1.0})


def test_batched_exponential_is_scipys():
    rng = np.random.default_rng(1)
    stack = rng.normal(size=(50, 4, 4)) * np.logspace(-4, 1.5, 50)[:, None, None]
    stack[0] = [[0, 1, 0, 0], [0, 0, 2e-4, 0], [0, 0, 0, 0], [0, 0, 0, 0]]   # defective
    stack[1] = np.diag([-900.0, -1.0, 0.0, 0.0])                          # stiff
    expected = np.array([scipy.linalg.expm(m) for m in stack])
    scale = np.abs(expected).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(_expm(stack) / scale, expected / scale, atol=1e-12)
