"""Monte Carlo and sweeps: seeded, executor-independent, failures kept as rows."""

from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest

from pmctl import paper_loop, simulate
from pmctl.cli import main
from pmctl.studies.montecarlo import draw_plants, monte_carlo, sweep

COEFFS = ["plant.F0", "plant.F1", "plant.Km0", "plant.Km1", "plant.Kn0", "plant.Kn1",
          "plant.B0i", "plant.B1i", "plant.B0d", "plant.B1d"]


def test_draws_are_seeded_uniform_and_bounded():
    a, b = draw_plants(2000, 0.1, seed=7), draw_plants(2000, 0.1, seed=7)
    assert sorted(a) == sorted(COEFFS)
    for key in a:
        assert np.array_equal(a[key], b[key])
        nominal = {"plant.F0": -103.36, "plant.B0i": 52.08}.get(key)
        if nominal is not None:
            ratio = a[key] / nominal
            assert ratio.min() >= 0.9
            assert ratio.max() <= 1.1
            assert ratio.mean() == pytest.approx(1.0, abs=0.005)     # mean of U(0.9, 1.1)
    other = draw_plants(5, seed=2)["plant.F1"]
    assert not np.array_equal(draw_plants(5, seed=1)["plant.F1"], other)
    with pytest.raises(ValueError, match=r"uncertainty must be in \[0, 1\)"):
        draw_plants(3, 1.5)
    with pytest.raises(ValueError, match="n must be >= 1"):
        draw_plants(0)


def test_table_is_the_same_for_any_executor_and_chunking():
    with ThreadPoolExecutor(2) as pool:
        threads = monte_carlo(n=6, T=2.0, executor=pool, chunk_size=2)
    with ProcessPoolExecutor(2) as pool:
        processes = monte_carlo(n=6, T=2.0, executor=pool, chunk_size=4)
    pd.testing.assert_frame_equal(threads, processes)
    assert list(threads.columns[:3]) == ["controller", "member", "error"]
    assert set(COEFFS) <= set(threads.columns)


def test_member_row_matches_a_single_run():
    with ThreadPoolExecutor(1) as pool:
        table = monte_carlo(n=3, T=3.0, executor=pool, seed=5)
    row = table.iloc[2]
    single = simulate(paper_loop("pbcndo", "C"), T=3.0, params={k: row[k] for k in COEFFS})
    from pmctl import metrics  # noqa: PLC0415

    assert row["rms_error"] == pytest.approx(metrics(single)["rms_error"], rel=1e-3)


def test_failing_member_is_a_row_and_costs_the_others_nothing():
    # a reference offset of 100 mm drives H1 = F1 - K1 x below zero: that member fails
    with ThreadPoolExecutor(2) as pool:
        table = sweep({"reference.offset": [0.023, 0.1, 0.03, 0.025]}, executor=pool, T=2.0,
                      chunk_size=4)
        clean = sweep({"reference.offset": [0.023, 0.03, 0.025]}, executor=pool, T=2.0)
    assert table["error"].notna().tolist() == [False, True, False, False]
    assert "H1 = F1 - B1 v - K1 x" in table.loc[1, "error"]
    assert np.isnan(table.loc[1, "rms_error"])
    good = table.drop(index=1).reset_index(drop=True)
    assert good["rms_error"].tolist() == clean["rms_error"].tolist()


def test_several_controllers_meet_the_same_plants():
    with ThreadPoolExecutor(2) as pool:
        table = monte_carlo(["pbc", "pbcndo"], n=4, T=2.0, executor=pool)
    pbc, ndo = (table[table.controller == c].reset_index(drop=True) for c in ("pbc", "pbcndo"))
    assert pbc[COEFFS].equals(ndo[COEFFS])
    assert (ndo["rms_error"] < pbc["rms_error"]).all()


def test_bad_study_arguments():
    with pytest.raises(ValueError, match="controller must be one of"):
        monte_carlo("lqr", n=2)
    with pytest.raises(ValueError, match=r"unknown sweep key 'friction\.mu'"):
        sweep({"friction.mu": [1.0]})
    with pytest.raises(ValueError, match="grid must map at least one"):
        sweep({})


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_table():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = monte_carlo(n=8, T=2.0, executor=client, chunk_size=3)
    with ProcessPoolExecutor(2) as pool:
        local = monte_carlo(n=8, T=2.0, executor=pool, chunk_size=5)
    pd.testing.assert_frame_equal(on_dask, local)


def test_cli_montecarlo(tmp_path, capsys):
    out, plot = tmp_path / "runs.csv", tmp_path / "rms.png"
    assert main(["montecarlo", "--n", "4", "--t-end", "2", "--controller", "pbcndo,pid",
                 "--out", str(out), "--plot", str(plot)]) == 0
    table = pd.read_csv(out)
    assert len(table) == 8
    assert sorted(table.controller.unique()) == ["pbcndo", "pid"]
    assert plot.read_bytes()[:4] == b"\x89PNG"
    text = capsys.readouterr().out
    assert "pbcndo: RMS error median" in text
    assert f"wrote 8 rows to {out}" in text


def test_cli_montecarlo_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["montecarlo", "--controller", "lqr", "--out", str(tmp_path / "x.csv")])
    assert stop.value.code == 2
    assert main(["montecarlo", "--n", "0", "--out", str(tmp_path / "x.csv")]) == 2
    assert "n must be >= 1" in capsys.readouterr().err


def test_friction_can_be_drawn_per_member():
    with ThreadPoolExecutor(2) as pool:
        table = monte_carlo(n=5, T=1.0, coulomb=(5.0, 20.0), executor=pool, seed=4)
        again = monte_carlo(n=5, T=1.0, coulomb=(5.0, 20.0), executor=pool, seed=4)
    assert table["friction.coulomb"].between(5.0, 20.0).all()
    assert table["friction.coulomb"].nunique() == 5
    pd.testing.assert_frame_equal(table, again)
    with pytest.raises(ValueError, match=r"coulomb range must satisfy 0 <= low <= high"):
        monte_carlo(n=2, coulomb=(20.0, 5.0))
