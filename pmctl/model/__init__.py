"""The muscle model: Table 1's coefficients, the force, spring and damping laws, their files.

The lowest layer of pmctl: every block, simulator, fit and figure reads the
model's equations (eq. 12-19) and coefficients from here, and this layer
imports nothing else of pmctl. All quantities in SI units.

- :mod:`pmctl.model.coefficients`: the sets C, C1, C2 of Table 1 [N, N/Pa,
  N/m, N/(m Pa), N s/m, N s/(m Pa)] and their checks;
- :mod:`pmctl.model.laws`: F(P), K(P), B(P, v) and the net muscle force [N],
  and its inverse, the pressure for a force [Pa];
- :mod:`pmctl.model.files`: coefficient sets saved to and read from JSON files.
"""

from .coefficients import (
    COEFFICIENT_KEYS,
    COEFFICIENT_UNITS,
    TABLE1,
    TABLE1_PRINTED,
    resolve_coefficients,
    spring_breakpoint,
)
from .files import (
    FILE_FORMAT,
    CoefficientSet,
    coefficients_argument,
    file_sha256,
    load_coefficients,
    save_coefficients,
)
from .laws import (
    DAMPING_RULES,
    damping_coefficients,
    net_muscle_force,
    pressure_for_net_force,
    spring_coefficients,
)

__all__ = [
    "COEFFICIENT_KEYS",
    "COEFFICIENT_UNITS",
    "DAMPING_RULES",
    "FILE_FORMAT",
    "TABLE1",
    "TABLE1_PRINTED",
    "CoefficientSet",
    "coefficients_argument",
    "damping_coefficients",
    "file_sha256",
    "load_coefficients",
    "net_muscle_force",
    "pressure_for_net_force",
    "resolve_coefficients",
    "save_coefficients",
    "spring_breakpoint",
    "spring_coefficients",
]
