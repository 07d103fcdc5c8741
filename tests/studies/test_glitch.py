"""The glitch study: the supervised sampled loop forgets one bad sample at 1, 5 and 10 ms."""

import math

import pytest

from pmctl.studies.glitch import GLITCHES, glitch_study


@pytest.mark.slow
def test_every_glitch_is_held_and_forgotten_at_every_sample_period():
    """The issue's criterion: within 0.5 s the RMS error is back within twice the one before
    the glitch, and no sample after that commands a pressure limit."""
    rows = glitch_study()
    assert {(r.Ts, r.glitch) for r in rows} == {(Ts, g) for Ts in (0.001, 0.005, 0.01)
                                                for g in GLITCHES}
    expected = {"x 10 mm off": (1, ("X_JUMP",)), "v 1 m/s off": (1, ("V_RANGE",)),
                "one NaN": (1, ("INPUT_NOT_FINITE",)), "five NaN": (5, ("INPUT_NOT_FINITE",))}
    for row in rows:
        assert row.recovered, row
        assert row.rms_after <= 2.0 * row.rms_before
        assert row.at_limit == 0.0
        assert row.faults == 0
        assert (row.held, row.causes) == expected[row.glitch]


def test_a_drop_out_longer_than_held_max_is_a_fault_and_not_recovered():
    # held_max = 10: the eleventh NaN in a row is never reached, the tenth latches FAULT
    row, = glitch_study(periods=(0.01,), glitches={"12 NaN": {"value": math.nan, "count": 12}},
                        settle=0.5, window=1.0)
    # samples 500 (t = 5 s) to 508 held, 509 latches FAULT, which lasts to the end (650)
    assert (row.held, row.faults) == (9, 650 - 509 + 1)
    assert not row.recovered       # the safe pressure P_min = 0 Pa: the mass is dropped
