"""The fast sampled paths against today's implementation (the reference) and closed forms.

The bound is 1e-9 m on the contraction at every sample. The reference integrates
between samples with LSODA at rtol 1e-10, atol 1e-12, which itself lies about 1e-10 m
from a run at rtol 1e-12 on these loops. The Python engine takes the very same solver
steps and must give the same numbers; the compiled continuous part (the default fast
engine on these loops) and the batch take their own DOP853 steps and must stay within
the bound.
"""

import control as ct
import numpy as np
import pytest
from codegen_support import compiler  # noqa: F401 - fixture

from pmctl import (
    closed_loop,
    friction,
    lugre_friction,
    muscle_plant,
    paper_loop,
    pressure_valve,
    reference,
)
from pmctl.sim.engine import CompiledLoop
from pmctl.sim.sampled import position_sensor, simulate_sampled, simulate_sampled_batch
from pmctl.sim.sampled.fast import ContinuousPart, simulate_sampled_fast
from pmctl.studies.montecarlo import draw_plants

BOUND = 1e-9  # m, at every sample


def _valve_loop():
    return closed_loop("pbcndo", plant=muscle_plant("C2"), disturbance=friction(10.0),
                       valve=pressure_valve(0.03))


#: name -> (loop, sensor): the paper's loop (PBCNDO on C2, 10 N Coulomb), PBC, PID,
#: PBCNDO behind a 30 ms valve, and PBCNDO reading a quantised, noisy sensor.
LOOPS = {
    "pbcndo": (lambda: paper_loop("pbcndo", "C2"), None),
    "pbc": (lambda: paper_loop("pbc", "C2"), None),
    "pid": (lambda: paper_loop("pid", "C2"), None),
    "valve": (_valve_loop, None),
    "sensor": (lambda: paper_loop("pbcndo", "C2"), lambda: position_sensor(1e-5, 30e-6, seed=4)),
}


def _setup(name):
    make_loop, make_sensor = LOOPS[name]
    return make_loop(), None if make_sensor is None else make_sensor()


def _x(resp_states, loop):
    return resp_states[loop.state_labels.index("plant_x")]


# --- one run: the Python engine takes the reference's steps, the compiled one its own --------

@pytest.mark.parametrize("name", LOOPS)
def test_python_engine_gives_the_reference_samples(name):
    loop, sensor = _setup(name)
    fast = simulate_sampled(loop, T=0.5, sensor=sensor, engine="python")
    ref = simulate_sampled(loop, T=0.5, sensor=sensor, engine="reference")
    assert np.array_equal(fast.states, ref.states)
    assert np.array_equal(fast.outputs, ref.outputs)


@pytest.mark.parametrize("name", LOOPS)
@pytest.mark.usefixtures("compiler")
def test_compiled_engine_stays_within_the_bound(name):
    loop, sensor = _setup(name)           # a sensor starts afresh at every run
    compiled = simulate_sampled_fast(loop, T=0.5, sensor=sensor, compiled=True)
    ref = simulate_sampled(loop, T=0.5, sensor=sensor, engine="reference")
    assert np.max(np.abs(_x(compiled.states, loop) - _x(ref.states, loop))) <= BOUND
    default = simulate_sampled(loop, T=0.5, sensor=sensor)        # engine="fast"
    assert np.array_equal(default.states, compiled.states)


@pytest.mark.slow
@pytest.mark.parametrize("name", LOOPS)
@pytest.mark.usefixtures("compiler")
def test_fast_engines_over_ten_seconds(name):
    # the PID chatters between its pressure limits from about 3.4 s, where the reference
    # itself moves by 2.5e-4 m between tolerances (see test_batch_over_the_whole_run)
    loop, sensor = _setup(name)
    ref = simulate_sampled(loop, sensor=sensor, engine="reference")
    assert np.array_equal(simulate_sampled(loop, sensor=sensor, engine="python").states,
                          ref.states)
    T = 3.0 if name == "pid" else 10.0
    compiled = simulate_sampled_fast(loop, T=T, sensor=sensor, compiled=True)
    assert np.max(np.abs(_x(compiled.states, loop)
                         - _x(ref.states, loop)[:compiled.time.size])) <= BOUND


def test_fast_engine_with_another_method_and_digital_blocks():
    loop = paper_loop("pbcndo", "C2")
    kw = {"T": 0.3, "method": "DOP853", "rtol": 1e-10, "atol": 1e-13, "digital": ["pbc"]}
    fast = simulate_sampled(loop, **kw)
    ref = simulate_sampled(loop, engine="reference", **kw)
    assert np.array_equal(fast.states, ref.states)


def test_engine_names_are_checked():
    with pytest.raises(ValueError, match="engine must be one of 'fast', 'python', 'reference'"):
        simulate_sampled(paper_loop(), T=0.1, engine="compiled")


# --- the continuous part --------------------------------------------------------------------

def test_continuous_part_is_what_moves_between_samples():
    def part(loop, digital=("pbc", "ndo")):
        return ContinuousPart(CompiledLoop(loop), list(digital))

    paper = part(paper_loop("pbcndo", "C2"))
    assert [s.block.name for s in paper.steps] == ["plant", "friction"]
    assert paper.states.tolist() == [True, True, False]          # plant_x, plant_v, ndo_z
    valve = part(_valve_loop())
    assert sorted(s.block.name for s in valve.steps) == ["friction", "plant", "valve"]
    assert valve.states.tolist() == [True, True, True, False]    # valve_P, x, v, ndo_z
    lugre = part(closed_loop("pbc", plant=muscle_plant("C2"), disturbance=lugre_friction()),
                 ["pbc"])
    assert sorted(s.block.name for s in lugre.stateful) == ["friction", "plant"]
    # with the controller alone digital, the observer moves with the plant
    observer = part(paper_loop("pbcndo", "C2"), ["pbc"])
    assert sorted(s.block.name for s in observer.stateful) == ["ndo", "plant"]
    assert "reference" in [s.block.name for s in observer.steps]


# --- the batch against closed forms ---------------------------------------------------------

A = np.array([[0.0, 1.0], [-2.0, -0.5]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0]])


def _linear_loop(controller):
    plant = ct.ss(A, B, C, 0.0, inputs=["u"], outputs=["y"], states=["p", "q"], name="lin")
    src = ct.nlsys(None, lambda t, x, u, p: np.array([1.0]), inputs=[], outputs=["r"],
                   name="src")
    return ct.interconnect([src, controller, plant], outlist=["lin.y", "ctrl.u"],
                           outputs=["y", "u"], name="sampled")


def test_batch_of_gains_matches_the_exact_zoh_discretisation():
    Ts, gains = 0.1, np.array([0.5, 2.0, 6.0])
    ctrl = ct.nlsys(None, lambda t, x, u, p: np.array([p["k"] * (u[0] - u[1])]),
                    inputs=["r", "y"], outputs=["u"], params={"k": 1.0}, name="ctrl")
    batch = simulate_sampled_batch(_linear_loop(ctrl), {"k": gains}, T=3.0, Ts=Ts,
                                   digital=["ctrl"], x0=np.zeros(2))
    d = ct.c2d(ct.ss(A, B, C, 0.0), Ts, method="zoh")
    for i, k in enumerate(gains):
        x = np.zeros(2)
        for kk in range(batch.time.size):
            assert np.max(np.abs(batch.states[:, i, kk] - x)) < BOUND
            u = k * (1.0 - (C @ x)[0])
            assert batch.signal("u")[i, kk] == pytest.approx(u, abs=BOUND)
            x = d.A @ x + d.B[:, 0] * u


def test_batch_digital_state_advances_by_forward_euler():
    kp, Ts = 2.0, 0.1
    ki = np.array([0.5, 1.5])
    ctrl = ct.nlsys(lambda t, x, u, p: np.array([u[0] - u[1]]),
                    lambda t, x, u, p: np.array([kp * (u[0] - u[1]) + p["ki"] * x[0]]),
                    inputs=["r", "y"], outputs=["u"], states=["i"], params={"ki": 1.0},
                    name="ctrl")
    batch = simulate_sampled_batch(_linear_loop(ctrl), {"ki": ki}, T=3.0, Ts=Ts,
                                   digital=["ctrl"], x0=np.zeros(3))
    d = ct.c2d(ct.ss(A, B, C, 0.0), Ts, method="zoh")
    for m in range(2):
        x, i = np.zeros(2), 0.0
        for kk in range(batch.time.size):
            assert np.max(np.abs(batch.states[1:, m, kk] - x)) < BOUND
            assert batch.states[0, m, kk] == pytest.approx(i, abs=1e-12)
            err = 1.0 - (C @ x)[0]
            x, i = d.A @ x + d.B[:, 0] * (kp * err + ki[m] * i), i + Ts * err


def test_batch_with_every_block_digital_is_forward_euler():
    # nothing moves between samples: the plant's state too advances by forward Euler
    Ts, gains = 0.05, np.array([1.0, 3.0])
    ctrl = ct.nlsys(None, lambda t, x, u, p: np.array([p["k"] * (u[0] - u[1])]),
                    inputs=["r", "y"], outputs=["u"], params={"k": 1.0}, name="ctrl")
    batch = simulate_sampled_batch(_linear_loop(ctrl), {"k": gains}, T=1.0, Ts=Ts,
                                   digital=["ctrl", "lin"], x0=np.zeros(2))
    for i, k in enumerate(gains):
        x = np.zeros(2)
        for kk in range(batch.time.size):
            assert np.max(np.abs(batch.states[:, i, kk] - x)) < 1e-12
            x = x + Ts * (A @ x + B[:, 0] * k * (1.0 - (C @ x)[0]))
    with pytest.raises(ValueError, match=r"x0 must be finite with shape \(2,\) or \(2, 2\)"):
        simulate_sampled_batch(_linear_loop(ctrl), {"k": gains}, T=0.1, x0=np.zeros(3))


# --- the batch against the reference --------------------------------------------------------

def _batch_vs_reference(name, T, members, engine="reference", compiled=None):
    """Largest |x_batch - x_reference| [m] over the samples and members.

    Every member is compared with the reference run at rtol 1e-12, atol 1e-14, whose own
    error is negligible (at its default rtol 1e-10 the reference itself lies up to 1.4e-9 m
    from it behind the valve with M = 3.2 kg); the first member, which has the loop's own
    parameters, also with the reference at its defaults.
    """
    loop, sensor = _setup(name)
    seeds = None if sensor is None else np.arange(len(members)) + 10
    batch = simulate_sampled_batch(loop, members, T=T, sensor=sensor, seeds=seeds,
                                   compiled=compiled)
    assert batch.errors == [None] * len(members)
    worst = 0.0
    for i, params in enumerate(members):
        if sensor is not None:
            sensor = position_sensor(sensor.resolution, sensor.noise, seed=int(seeds[i]))
        runs = [{"rtol": 1e-12, "atol": 1e-14}] + ([{}] if i == 0 else [])
        for tolerances in runs:
            ref = simulate_sampled(loop, T=T, params=params, sensor=sensor, engine=engine,
                                   **tolerances)
            worst = max(worst, np.max(np.abs(_x(batch.states[:, i], loop)
                                             - _x(ref.states, loop))))
    return worst


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
@pytest.mark.parametrize("name", LOOPS)
@pytest.mark.usefixtures("compiler")
def test_batch_members_match_their_reference_runs(name, compiled):
    members = [{"plant.M": 3.0}, {"plant.M": 3.2}]
    assert _batch_vs_reference(name, 0.5, members, compiled=compiled) <= BOUND


@pytest.mark.slow
@pytest.mark.parametrize(("name", "T"), [("pbcndo", 10.0), ("pbc", 10.0), ("valve", 10.0),
                                         ("sensor", 10.0), ("pid", 3.0)])
def test_batch_over_the_whole_run(name, T):
    # the sampled PID at Ts = 10 ms chatters between the pressure limits (0 and 600 kPa) on the
    # lower half of every reference period from about 3.4 s on C2 (earlier on other plants),
    # where the reference itself moves by 2.5e-4 m between rtol 1e-10 and 1e-12: compared on
    # C2 up to 3 s. The reference runs use the Python engine, which gives its samples to the
    # last bit (test_fast_engines_over_ten_seconds). The batch runs compiled.
    plants = draw_plants(1, 0.1, seed=5)
    members = [{"plant.M": 3.0}] + ([{k: v[0] for k, v in plants.items()}]
                                    if name != "pid" else [])
    assert _batch_vs_reference(name, T, members, engine="python", compiled=True) <= BOUND


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
@pytest.mark.usefixtures("compiler")
def test_a_member_does_not_depend_on_its_batch(compiled):
    loop = paper_loop("pbcndo", "C")
    plants = draw_plants(5, 0.1, seed=2)
    sensor = position_sensor(1e-5, 30e-6)
    seeds = np.array([7, 8, 9, 10, 11])
    whole = simulate_sampled_batch(loop, plants, T=0.5, sensor=sensor, seeds=seeds,
                                   compiled=compiled)
    part = simulate_sampled_batch(loop, {k: v[[3, 1]] for k, v in plants.items()}, T=0.5,
                                  sensor=sensor, seeds=seeds[[3, 1]], compiled=compiled)
    assert np.array_equal(whole.states[:, [3, 1]], part.states)
    assert np.array_equal(whole.outputs[:, [3, 1]], part.outputs)


@pytest.mark.usefixtures("compiler")
def test_compiled_batch_does_not_depend_on_its_threads():
    plants = draw_plants(100, 0.1, seed=3)
    runs = [simulate_sampled_batch(paper_loop("pbcndo", "C"), plants, T=0.3, threads=threads,
                                   compiled=True) for threads in (1, 3)]
    assert np.array_equal(runs[0].states, runs[1].states)
    assert np.array_equal(runs[0].steps, runs[1].steps)


@pytest.mark.usefixtures("compiler")
def test_a_member_whose_compiled_interval_fails_stops_alone():
    # a friction smoothed at 1e-12 m/s makes the second member too stiff for steps of 1e-7 s
    loop = paper_loop("pbcndo", "C2")
    kw = {"T": 0.3, "h_min": 1e-7, "compiled": True}
    batch = simulate_sampled_batch(loop, {"friction.v_s": [1e-3, 1e-12, 1e-3]}, **kw)
    healthy = simulate_sampled_batch(loop, {"friction.v_s": [1e-3]}, **kw)
    assert batch.errors[0] is None
    assert batch.errors[2] is None
    assert batch.errors[1].startswith("step size fell below 1e-07 s between t = ")
    assert np.isnan(batch.states[0, 1, -1])
    assert np.array_equal(batch.states[:, 0], healthy.states[:, 0])
    assert np.array_equal(batch.states[:, 2], healthy.states[:, 0])


def test_sensor_seeds_map_to_members():
    loop = paper_loop("pbcndo", "C2")
    sensor = position_sensor(1e-5, 1e-4, seed=3)
    same = simulate_sampled_batch(loop, {"plant.M": [3.0, 3.0]}, T=0.3, sensor=sensor)
    assert np.array_equal(same.states[:, 0], same.states[:, 1])       # both read seed 3
    own = simulate_sampled_batch(loop, {"plant.M": [3.0, 3.0]}, T=0.3, sensor=sensor,
                                 seeds=[3, 4])
    assert np.array_equal(own.states[:, 0], same.states[:, 0])
    assert not np.array_equal(own.states[:, 1], own.states[:, 0])
    single = simulate_sampled(loop, T=0.3, sensor=position_sensor(1e-5, 1e-4, seed=4))
    assert np.max(np.abs(own.signal("x")[1] - single.outputs[0])) <= BOUND


def test_a_failing_member_stops_alone():
    # a continuous load that blows up for the member with "load.rate" > 0
    load = ct.nlsys(lambda t, x, u, p: np.array([p["rate"] * (x[0] + 1.0)]),
                    lambda t, x, u, p: np.array([0.0 * x[0]]), inputs=[], outputs=["d"],
                    states=["w"], params={"rate": 0.0}, name="load")
    loop = closed_loop("pbcndo", plant=muscle_plant("C2"), disturbance=load,
                       reference=reference())
    batch = simulate_sampled_batch(loop, {"rate": [0.0, 1e6]}, T=0.5, x0=None)
    healthy = simulate_sampled_batch(loop, {"rate": [0.0]}, T=0.5)
    assert batch.errors[0] is None
    assert "step size fell below" in batch.errors[1]
    assert np.isnan(batch.states[0, 1, -1])
    assert np.array_equal(batch.states[:, 0], healthy.states[:, 0])


def test_a_member_whose_digital_law_is_undefined_fails_alone():
    """F0 = 3000 N pulls the mass to where H1 = F1 - B1 v - K1 x <= 0: that member's PBC
    raises as its single run does, and the others run on as if it had not been there."""
    loop = paper_loop("pbcndo", "C2")
    nominal = muscle_plant("C2").params["plant.F0"]
    F0 = [nominal, 3000.0, nominal]
    batch = simulate_sampled_batch(loop, {"plant.F0": F0}, T=1.0)
    with pytest.raises(ValueError, match="H1") as single:
        simulate_sampled(loop, T=1.0, params={"plant.F0": 3000.0})
    assert batch.errors[0] is None
    assert batch.errors[2] is None
    assert batch.errors[1] == str(single.value).splitlines()[0]
    healthy = simulate_sampled_batch(loop, {"plant.F0": [F0[0]]}, T=1.0)
    assert np.array_equal(batch.states[:, 0], healthy.states[:, 0])
    assert np.array_equal(batch.states[:, 2], healthy.states[:, 0])
    failed_at = np.flatnonzero(np.isnan(batch.states[0, 1]))[0]
    assert 0 < failed_at < batch.time.size - 1       # recorded until the sample that raised


def test_batch_arguments_are_checked():
    loop = paper_loop("pbcndo", "C2")
    with pytest.raises(ValueError, match="sample period Ts must be a finite number > 0"):
        simulate_sampled_batch(loop, {"plant.M": [3.0]}, T=0.1, Ts=0.0)
    with pytest.raises(ValueError, match="seeds must give one seed per member"):
        simulate_sampled_batch(loop, {"plant.M": [3.0, 3.1]}, T=0.1,
                               sensor=position_sensor(), seeds=[1, 2, 3])
    with pytest.raises(ValueError, match="no block 'pump' to run digitally"):
        simulate_sampled_batch(loop, {"plant.M": [3.0]}, T=0.1, digital=["pump"])
    with pytest.raises(ValueError, match=r"plant\.M \(mass M\)"):
        simulate_sampled_batch(loop, {"plant.M": [3.0, -1.0]}, T=0.1)
    held = closed_loop("pbc", reference=reference(lambda t: (0.025, 0.0, 0.0)))
    with pytest.raises(ValueError, match="block 'reference' wraps a user function of one time"):
        simulate_sampled_batch(held, {"plant.M": [3.0]}, T=0.1)
