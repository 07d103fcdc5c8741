import json
import subprocess
import sys

import pytest

from pmctl import closed_loop, friction, metrics, muscle_plant, simulate
from pmctl.cli import main


def test_json_output_matches_the_library(capsys):
    assert main(["simulate", "--controller", "pbc", "--plant", "C2", "--coulomb", "5",
                 "--t-end", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    loop = closed_loop("pbc", plant=muscle_plant("C2"), disturbance=friction(5.0))
    expected = metrics(simulate(loop, T=2.0))
    assert out["controller"] == "pbc"
    assert out["plant"] == "C2"
    for key, value in expected.items():
        assert out[key] == pytest.approx(value, rel=1e-12)


def test_table_output_and_plot(tmp_path, capsys):
    plot = tmp_path / "track.png"
    assert main(["simulate", "--t-end", "1", "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "pbcndo on plant C" in out
    assert "rms_error" in out
    assert f"plot written to {plot}" in out
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("args", "message"), [
    (["--mass", "-1"], "plant.M (mass M) must be > 0 kg, got -1.0"),
    (["--coulomb", "-2"], "friction.coulomb (Coulomb friction) must be >= 0 N, got -2.0"),
    (["--eta-gain", "nan"], "pbc.eta_gain (damping injection gain eta_gain) must be >= 0"),
    (["--t-end", "0"], "end time T must be a finite number > 0 s"),
    (["--plant", "C3"], "--plant must be one of C, C1, C2 or a coefficient JSON file"),
    (["--mass", "heavy"], "argument --mass: invalid float value: 'heavy'"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    proc = subprocess.run([sys.executable, "-m", "pmctl", "simulate", "--t-end", "0.1", *args],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert message in lines[0]
    assert "Traceback" not in proc.stderr
