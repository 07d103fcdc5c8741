"""Muscles for the identification tests: not Table 1, from 0.5 to 10 times its forces."""

import functools

import numpy as np

from pmctl import TABLE1
from pmctl.identify import example_muscle, excitation_profile, synthetic_record

#: (name, coefficient set, spring law, mass of a dynamic test [kg])
MUSCLES = [
    ("half", example_muscle(0.5, seed=1), "two-range", 1.5),
    ("one-line x3", example_muscle(3.0, one_range=True, seed=2), "one-range", 9.0),
    ("x10", example_muscle(10.0, seed=3), "two-range", 30.0),
]

#: Held pressures of the static tests [Pa].
STATIC_PRESSURES = np.arange(100e3, 601e3, 50e3)

STATIC_KEYS = ("F0", "F1", "Km0", "Km1", "Kn0", "Kn1")


def inside(fit, truth, keys):
    """Which keys' true values lie inside the fit's 95 % intervals."""
    return {k: fit.intervals[k][0] <= truth[k] <= fit.intervals[k][1] for k in keys}


#: Relative tolerance of the records that noise is added to: their simulation error is
#: below 1 nm, 1e-4 of the 10 um position noise (rtol 1e-12, for the exact fits, costs
#: about 2.5 times as much).
NOISY_RTOL = 1e-10


@functools.cache
def records(index, dt=2e-3, T=10.0, bandwidth=0.4, rtol=1e-12):
    """Noise-free chirp and triangle records of muscle ``index`` (-1: Table 1 C, 3 kg).

    The second record carries twice the mass. For a fit that filters the pressure, the
    bandwidth must stay under a twelfth of the loaded muscle's natural frequency (0.2 Hz
    for these muscles with twice their mass). ``rtol``: of the simulation
    (:data:`NOISY_RTOL` for records that noise is added to).
    """
    coeffs, mass = (TABLE1["C"], 3.0) if index < 0 else (MUSCLES[index][1], MUSCLES[index][3])
    low = 150e3 if index < 0 else 100e3
    high = 420e3 if index < 0 else 600e3
    kw = {"T": T, "dt": dt, "bandwidth": bandwidth, "settle": 0.5}
    return (synthetic_record(coeffs, excitation_profile("chirp", (low, high), **kw), M=mass,
                             rtol=rtol),
            synthetic_record(coeffs, excitation_profile("triangle", (low, high), **kw),
                             M=2 * mass, rtol=rtol))
