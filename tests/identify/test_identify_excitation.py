"""Excitation profiles: in range, flat ends, band-limited as designed."""

import math

import numpy as np
import pytest

from pmctl.identify import EXCITATIONS, excitation, excitation_profile


@pytest.mark.parametrize("kind", EXCITATIONS)
def test_profiles_stay_in_range_and_start_and_end_held(kind):
    t, P = excitation_profile(kind, (120e3, 480e3), T=30.0, seed=3)
    assert t[0] == 0.0
    assert t[-1] == pytest.approx(30.0)
    assert np.all((P >= 120e3) & (P <= 480e3))
    settle = t <= 1.0
    end = t >= 29.0
    assert np.ptp(P[settle]) < 1e-6
    assert P[0] == pytest.approx(120e3)
    assert np.ptp(P[end]) < 1e-6
    assert P[-1] == pytest.approx(120e3)
    assert np.ptp(P) > 0.9 * 360e3               # it uses the range


@pytest.mark.parametrize("kind", EXCITATIONS)
def test_content_above_four_bandwidths_is_negligible(kind):
    # Gaussian smoothing with sigma = 1 / (2 pi B) scales the spectrum by exp(-(f/B)^2 / 2):
    # at 4 B that is exp(-8) = 3.4e-4 of the unsmoothed profile's
    bandwidth = 0.4
    t, P = excitation_profile(kind, (150e3, 420e3), T=40.0, bandwidth=bandwidth)
    spectrum = np.abs(np.fft.rfft(P - P.mean()))
    f = np.fft.rfftfreq(P.size, t[1] - t[0])
    assert spectrum[f > 4 * bandwidth].max() < math.exp(-8) * spectrum.max()


def test_steps_are_seeded_and_held():
    a = excitation_profile("steps", T=20.0, seed=1)[1]
    b = excitation_profile("steps", T=20.0, seed=1)[1]
    c = excitation_profile("steps", T=20.0, seed=2)[1]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_dataframe_and_bad_input():
    profile = excitation("chirp", T=12.0)
    assert list(profile.columns) == ["t", "P"]
    with pytest.raises(ValueError, match="kind must be one of 'steps', 'chirp', 'triangle'"):
        excitation_profile("square")
    with pytest.raises(ValueError, match=r"P_range must satisfy 0 <= low < high <= 1e6 Pa"):
        excitation_profile("chirp", (400e3, 200e3))
    with pytest.raises(ValueError, match="duration T must exceed"):
        excitation_profile("chirp", T=3.0)
    with pytest.raises(ValueError, match="bandwidth must be a finite number > 0 Hz"):
        excitation_profile("chirp", bandwidth=0.0)
