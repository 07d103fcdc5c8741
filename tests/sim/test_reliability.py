"""Failures that explain themselves, warnings in the result, long runs, determinism."""

import tracemalloc

import control as ct
import numpy as np
import pytest
from conftest import constant_force

from pmctl import SimulationError, closed_loop, muscle_plant, ndo, pbc_controller, signal, simulate
from pmctl.sim.simulate import _checked
from pmctl.studies.montecarlo import monte_carlo


def test_pressure_limit_and_model_band_are_reported_in_the_result():
    clipped = simulate(closed_loop(pbc_controller(P_max=300e3), observer=ndo()), T=4.0)
    assert any("pressure at a limit of pbc ([0, 300000] Pa)" in w for w in clipped.warnings)
    heavy = simulate(closed_loop("pbcndo", plant=muscle_plant("C2", M=10.0)), T=4.0)
    assert any("outside the 150-420 kPa band" in w for w in heavy.warnings)
    assert simulate(closed_loop("pbcndo", plant=muscle_plant("C2")), T=4.0).warnings == []


def test_a_solver_that_gives_up_says_when_where_and_why():
    # what simulate receives from the solver when it stops early: the last state reached
    loop = closed_loop("pbcndo")
    t = np.linspace(0.0, 0.37, 38)
    states = np.vstack([np.full_like(t, 0.02), np.full_like(t, -1e-4), np.full_like(t, 3.0)])
    stopped = ct.TimeResponseData(t, np.zeros((9, t.size)), states, None, issiso=False,
                                  output_labels=loop.output_labels,
                                  state_labels=loop.state_labels, success=False,
                                  message="Required step size is less than spacing between "
                                          "numbers.")
    with pytest.raises(SimulationError) as failure:
        _checked(stopped, loop, 2.0)
    text = str(failure.value)
    assert "stopped at t = 0.37 s with plant_x = 0.02, plant_v = -0.0001, ndo_z = 3" in text
    assert "Required step size" in text
    assert "Hint: a stiff friction (small friction.v_s" in text


@pytest.mark.slow
def test_a_1000_s_run_has_bounded_memory_and_no_observer_drift():
    loop = closed_loop("pbcndo", plant=muscle_plant("C"), disturbance=constant_force(7.0))
    tracemalloc.start()
    resp = simulate(loop, T=1000.0)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    samples = resp.time.size
    assert samples == 100001
    # the result itself is 13 signals x 100001 samples x 8 bytes = 10 MB; nothing per step
    assert peak < 40 * 13 * 8 * samples
    estimate_error = np.abs(signal(resp, "d_hat") - 7.0)
    assert estimate_error[-1000:].max() < 1e-6          # converged and stays there
    assert np.abs(signal(resp, "e"))[-1000:].max() < 1e-6


def test_monte_carlo_is_bit_identical_across_runs():
    first = monte_carlo(n=6, T=1.0, seed=11, chunk_size=3)
    again = monte_carlo(n=6, T=1.0, seed=11, chunk_size=6)
    assert first.equals(again)
    assert not first.equals(monte_carlo(n=6, T=1.0, seed=12, chunk_size=3))


@pytest.mark.slow
def test_a_failing_monte_carlo_member_is_a_row_and_the_others_are_untouched(monkeypatch):
    from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415

    from pmctl.studies import montecarlo as studies  # noqa: PLC0415
    from pmctl.studies.montecarlo import draw_plants, run_members  # noqa: PLC0415

    # plant 17 of 30 with half its force gain: H1 = F1 - B1 v - K1 x reaches 0 at half the
    # contraction it would, well inside the reference's range, so the PBC run fails there.
    # (A plant drawn at the margin fails or not with the machine's rounding.)
    plants = draw_plants(30, seed=2)
    plants["plant.F1"][17] *= 0.5
    monkeypatch.setattr(studies, "draw_plants",
                        lambda *args, **kwargs: {k: v.copy() for k, v in plants.items()})
    with ThreadPoolExecutor(2) as pool:
        table = monte_carlo("pbc", n=30, seed=2, executor=pool, chunk_size=10)
        failed = table[table["error"].notna()]
        assert failed["member"].tolist() == [17]
        assert "H1 = F1 - B1 v - K1 x" in failed["error"].iloc[0]
        keep = [i for i in range(30) if i != 17]
        clean = run_members({"controller": "pbc", "plant": "C"},
                            {k: v[keep] for k, v in plants.items()}, executor=pool)
    others = table[table["error"].isna()]
    assert others["rms_error"].tolist() == [row["rms_error"] for row in clean]
