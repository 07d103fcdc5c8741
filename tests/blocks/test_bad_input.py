"""Every non-physical setting is a ValueError that names the quantity and its range."""

import pytest

from pmctl import TABLE1, friction, muscle_plant, ndo, pbc_controller, pid_controller, reference

NAN = float("nan")


@pytest.mark.parametrize(("factory", "kwargs", "message"), [
    (muscle_plant, {"M": 0.0}, r"plant.M \(mass M\) must be > 0 kg, got 0.0"),
    (muscle_plant, {"M": -2.0}, r"plant.M \(mass M\) must be > 0 kg"),
    (muscle_plant, {"g": NAN}, r"plant.g \(gravity g\) must be >= 0 m/s\^2, got nan"),
    (muscle_plant, {"coeffs": "C4"}, r"unknown coefficient preset 'C4'"),
    (muscle_plant, {"damping": "fast"}, r"damping rule must be one of 'velocity'"),
    (muscle_plant, {"v_blend": 0.0}, r"v_blend\) must be > 0 m/s"),
    (pbc_controller, {"M": -1.0}, r"pbc.M \(mass M\) must be > 0 kg"),
    (pbc_controller, {"eta_gain": -5.0}, r"pbc.eta_gain .* must be >= 0 N s/m, got -5.0"),
    (pbc_controller, {"eta_gain": float("inf")}, r"pbc.eta_gain .* got inf"),
    (pbc_controller, {"P_min": 300e3, "P_max": 200e3},
     r"P_max > P_min, got P_min = 300000 Pa and P_max = 200000 Pa"),
    (pbc_controller, {"P_min": 100e3, "P_max": 100e3}, r"P_max > P_min"),
    (pbc_controller, {"P_min": -1.0}, r"pbc.P_min \(lower pressure limit P_min\) must be >= 0 Pa"),
    (pbc_controller, {"coeffs": {**TABLE1["C"], "F1": NAN}}, r"coefficient F1 must be finite"),
    (ndo, {"c2": 0.0}, r"ndo.c2 \(observer gain c2\) must be > 0 N s/m, got 0.0"),
    (ndo, {"c1": -1.0}, r"ndo.c1 \(observer gain c1\) must be >= 0 N/m"),
    (ndo, {"M": 0.0}, r"ndo.M \(mass M\) must be > 0 kg"),
    (pid_controller, {"kp": -1.0}, r"pid.kp \(proportional gain kp\) must be >= 0 Pa/m"),
    (pid_controller, {"ki": NAN}, r"pid.ki \(integral gain ki\) must be >= 0 Pa/\(m s\)"),
    (pid_controller, {"kd": -3.0}, r"pid.kd \(derivative gain kd\) must be >= 0 Pa s/m"),
    (pid_controller, {"tau_d": 0.0}, r"pid.tau_d .* must be > 0 s"),
    (pid_controller, {"P_max": 0.0}, r"pid.P_max \(upper pressure limit P_max\) must be > 0 Pa"),
    (pid_controller, {"derivative": "ideal"}, r"PID derivative mode must be one of"),
    (friction, {"coulomb": -1.0}, r"friction.coulomb \(Coulomb friction\) must be >= 0 N"),
    (friction, {"viscous": -0.1}, r"friction.viscous .* must be >= 0 N s/m"),
    (friction, {"v_s": 0.0}, r"friction.v_s .* must be > 0 m/s"),
    (reference, {"shape": "square"}, r"reference shape must be one of 'sine', 'step'"),
    (reference, {"shape": "step", "rise_time": 0.0}, r"reference.rise_time .* must be > 0 s"),
    (reference, {"amplitude": NAN}, r"reference.amplitude \(sine amplitude\) must be finite"),
])
def test_bad_settings_are_rejected(factory, kwargs, message):
    with pytest.raises(ValueError, match=message):
        factory(**kwargs)


def test_block_name_is_the_prefix_in_messages():
    with pytest.raises(ValueError, match=r"rig.M \(mass M\)"):
        muscle_plant(M=0.0, name="rig")
