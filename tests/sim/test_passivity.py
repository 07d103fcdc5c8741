"""The passivity inequality V' <= y u of the paper's argument, checked along runs."""

import pytest

from pmctl import closed_loop, friction, muscle_plant, ndo, pbc_controller, simulate
from pmctl.sim.passivity import passivity_check, passivity_signals


@pytest.mark.parametrize("observer", [False, True])
def test_passivity_holds_on_the_nominal_plant(observer):
    loop = closed_loop(pbc_controller(eta_gain=50.0), observer=ndo() if observer else None,
                       plant=muscle_plant("C"), disturbance=friction(10.0))
    resp = simulate(loop, T=4.0, dt=0.0005)
    check = passivity_check(resp)
    assert check["holds"], check
    sig = passivity_signals(resp)
    # V' equals the supply minus the dissipation x1^2 (closed form), up to the finite difference
    residual = sig["V_dot"] - (sig["supply"] - sig["dissipation"])
    assert abs(residual).max() < 1e-3 * abs(sig["supply"]).max()


def test_passivity_holds_for_the_generalised_law():
    gains = {"eta_gain": 80.0, "slope": 10.0, "stiffness": 300.0}
    loop = closed_loop(pbc_controller(**gains), observer=ndo(), plant=muscle_plant("C"),
                       disturbance=friction(10.0))
    assert passivity_check(simulate(loop, T=2.0, dt=0.0005), **gains)["holds"]


@pytest.mark.parametrize("plant", ["C1", "C2"])
def test_model_error_breaks_the_inequality_and_says_by_how_much(plant):
    loop = closed_loop(pbc_controller(eta_gain=50.0), observer=ndo(), plant=muscle_plant(plant),
                       disturbance=friction(10.0))
    check = passivity_check(simulate(loop, T=4.0, dt=0.001))
    assert not check["holds"]
    assert check["relative"] > 1e-2            # the 10 % model error is not small
    assert 0.0 <= check["time"] <= 4.0
