"""The batch path: every member equals its own single run; members never affect each other."""

import numpy as np
import pytest

from pmctl import closed_loop, friction, metrics, muscle_plant, signal, simulate
from pmctl.sim.batch import batch_metrics, simulate_batch
from pmctl.sim.sampled import position_sensor, simulate_sampled_batch
from pmctl.studies.montecarlo import draw_plants


@pytest.fixture(scope="module")
def loop():
    return closed_loop("pbcndo", plant=muscle_plant("C"), disturbance=friction(10.0))


@pytest.fixture(scope="module")
def plants():
    return draw_plants(8, uncertainty=0.1, seed=3)


@pytest.fixture(scope="module")
def batch(loop, plants):
    return simulate_batch(loop, plants, T=10.0)


@pytest.mark.slow
def test_every_member_matches_its_single_run(loop, plants, batch):
    assert batch.errors == [None] * 8
    worst = 0.0
    for i in range(8):
        single = simulate(loop, params={k: v[i] for k, v in plants.items()})
        worst = max(worst, np.max(np.abs(signal(single, "x") - batch.signal("x")[i])))
        m_single = metrics(single)
        m_batch = {k: v[i] for k, v in batch_metrics(batch).items()}
        assert m_batch["rms_error"] == pytest.approx(m_single["rms_error"], rel=1e-3)
        assert m_batch["peak_pressure"] == pytest.approx(m_single["peak_pressure"], rel=1e-3)
    assert worst < 1e-6


def test_members_do_not_depend_on_their_companions(loop, plants):
    part = {k: v[2:5] for k, v in plants.items()}
    whole = simulate_batch(loop, plants, T=2.0)
    alone = simulate_batch(loop, part, T=2.0)
    assert np.array_equal(whole.states[:, 2:5], alone.states)
    assert np.array_equal(whole.outputs[:, 2:5], alone.outputs)


def test_list_of_dicts_equals_mapping_of_arrays(loop, plants):
    as_list = [{k: v[i] for k, v in plants.items()} for i in range(3)]
    a = simulate_batch(loop, as_list, T=1.0)
    b = simulate_batch(loop, {k: v[:3] for k, v in plants.items()}, T=1.0)
    assert np.array_equal(a.states, b.states)


def test_shared_and_varied_parameters(loop):
    batch = simulate_batch(loop, {"friction.coulomb": [0.0, 10.0, 30.0], "plant.M": 3.0},
                           T=4.0)
    rms = batch_metrics(batch)["rms_error"]
    assert rms[0] < rms[1] < rms[2]
    assert batch.signal("d")[0].tolist() == [0.0] * batch.time.size


def test_loop_with_external_input_holds_it_at_zero():
    loop = closed_loop("pbc", disturbance=friction(0.0))
    batch = simulate_batch(loop, {"pbc.eta_gain": [50.0, 500.0]}, T=1.0)
    single = simulate(loop, T=1.0, params={"pbc.eta_gain": 500.0})
    assert np.max(np.abs(batch.signal("x")[1] - signal(single, "x"))) < 1e-6


@pytest.mark.parametrize(("params", "message"), [
    ({"plant.M": [3.0, -1.0]}, r"plant.M \(mass M\) must be > 0 kg, got -1.0 for member 1"),
    ({"plant.M": [3.0, 2.0], "pbc.M": [3.0, 3.0, 3.0]}, "same number of values"),
    ({"plant.mass": [3.0]}, "unknown parameter 'plant.mass'"),
    ({}, "params must map parameter names"),
    ([], "at least one member"),
])
def test_bad_batch_parameters(loop, params, message):
    with pytest.raises(ValueError, match=message):
        simulate_batch(loop, params, T=0.5)


def test_signal_lookup(batch):
    assert batch.signal("plant_x").shape == (8, 1001)
    assert batch.n == 8
    with pytest.raises(ValueError, match="batch has no signal 'y'"):
        batch.signal("y")


def test_a_sample_period_makes_the_batch_sampled():
    loop = closed_loop("pbcndo")
    members = {"plant.M": [2.8, 3.3]}
    sampled = simulate_batch(loop, members, T=0.3, Ts=0.01, sensor=position_sensor(1e-5, 1e-5),
                             seeds=[1, 2])
    direct = simulate_sampled_batch(loop, members, T=0.3, Ts=0.01,
                                    sensor=position_sensor(1e-5, 1e-5), seeds=[1, 2])
    assert np.array_equal(sampled.states, direct.states)
    assert np.array_equal(sampled.time, np.arange(31) * 0.01)
    with pytest.raises(ValueError, match="pass Ts or dt, not both"):
        simulate_batch(loop, members, T=0.3, Ts=0.01, dt=0.01)
    with pytest.raises(TypeError, match=r"\['sensor'\], which only a sampled batch"):
        simulate_batch(loop, members, T=0.3, sensor=position_sensor())
