"""pmctl identify: CSV files in, a coefficient file out, used by pmctl simulate."""

import csv
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from pmctl import TABLE1, load_coefficients
from pmctl.cli import main
from pmctl.identify import excitation_profile, synthetic_record, synthetic_static


def _write(path, columns):
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows(zip(*columns.values(), strict=True))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rig")
    points = synthetic_static("C", np.arange(150e3, 451e3, 50e3))
    _write(folder / "static.csv", {"P": points["P"] / 1e3, "x": points["x"] * 1e3,
                                   "F": points["F"]})
    t, P = excitation_profile("chirp", (150e3, 420e3), T=8.0, dt=4e-3, bandwidth=0.3,
                              settle=0.3)
    record = synthetic_record("C", (t, P), M=3.0)
    _write(folder / "run1.csv", {"t": t, "P": P / 1e3, "x": record["x"] * 1e3})
    return folder


def _pmctl(*args):
    return subprocess.run([sys.executable, "-m", "pmctl", *args], capture_output=True,
                          text=True, check=False)


@pytest.mark.slow
def test_identify_then_simulate_round_trip(files):
    out = files / "muscle.json"
    proc = _pmctl("identify", "--static", str(files / "static.csv"), "--dynamic",
                  str(files / "run1.csv"), "--mass", "3", "--units", "P=kPa,x=mm",
                  "--out", str(out), "--plot", str(files / "fit.png"))
    assert proc.returncode == 0, proc.stderr
    assert "P_star" in proc.stdout
    assert "B0i" in proc.stdout
    assert "95 %" in proc.stdout
    coeffs = load_coefficients(out)
    for key in ("F0", "F1", "Km0", "Km1", "Kn0", "Kn1"):      # noise-free static points
        assert coeffs[key] == pytest.approx(TABLE1["C"][key], rel=1e-9)
    for key in ("B0i", "B0d"):                                # one short record, damping only
        assert coeffs[key] == pytest.approx(TABLE1["C"][key], rel=1e-3)
    document = json.loads(out.read_text())
    assert document["provenance"]["sources"][0]["sha256"]
    assert (files / "fit.png").read_bytes()[:4] == b"\x89PNG"
    run = _pmctl("simulate", "--coeffs", str(out), "--t-end", "2", "--json")
    preset = _pmctl("simulate", "--coeffs", "C", "--t-end", "2", "--json")
    assert run.returncode == 0, run.stderr
    rms, rms_c = (json.loads(p.stdout)["rms_error"] for p in (run, preset))
    assert rms == pytest.approx(rms_c, rel=1e-2)


@pytest.mark.parametrize(("args", "message"), [
    (["--static", "missing.csv"], "cannot read missing.csv"),
    (["--static", "{static}", "--dynamic", "{run}"], "--dynamic needs --mass"),
    (["--static", "{static}", "--units", "P=atm"], "unit of pressure column 'P' must be one of"),
    (["--static", "{static}", "--units", "Pkpa"], "must be comma-separated NAME=VALUE pairs"),
    (["--static", "{run}"], "missing column 'F'"),
])
def test_bad_files_are_one_line_and_exit_2(files, args, message):
    args = [a.format(static=files / "static.csv", run=files / "run1.csv") for a in args]
    proc = _pmctl("identify", *args, "--out", str(files / "bad.json"))
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert message in lines[0]


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--plot", "fit.jpgg", r"--plot .*fit.jpgg: unknown image format 'jpgg'; use one of .*png"),
    ("--plot", "fit", r"unknown image format '\(none\)'"),
    ("--plot", "missing/fit.png", r"--plot missing/fit.png: the folder .* does not exist"),
    ("--out", "missing/muscle.json", r"--out missing/muscle.json: the folder .* does not exist"),
])
def test_an_output_that_cannot_be_written_is_refused_before_anything_is(
        files, tmp_path, monkeypatch, capsys, option, value, message):
    monkeypatch.chdir(tmp_path)
    args = {"--out": "muscle.json", "--plot": None, option: value}
    argv = ["identify", "--static", str(files / "static.csv"), "--units", "P=kPa,x=mm"]
    argv += [word for key, v in args.items() if v is not None for word in (key, v)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert re.search(message, err[0]), err[0]
    assert list(tmp_path.iterdir()) == []              # nothing written
