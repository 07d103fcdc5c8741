"""The muscle model: Table 1's coefficients, the force, spring and damping laws, their files.

The lowest layer of pmctl: every block, simulator, fit and figure reads the
model's equations (eq. 12-19) and coefficients from here, and this layer
imports nothing else of pmctl. All quantities in SI units.

- :mod:`pmctl.model.coefficients`: the sets C, C1, C2 of Table 1 [N, N/Pa,
  N/m, N/(m Pa), N s/m, N s/(m Pa)] and their checks;
- :mod:`pmctl.model.laws`: F(P), K(P), B(P, v) and the net muscle force [N],
  and its inverse, the pressure for a force [Pa];
- :mod:`pmctl.model.files`: coefficient sets saved to and read from JSON files;
- :mod:`pmctl.model.pneumatics`: the ISO 6358 mass flow of a valve [kg/s] and the pressure
  rate of the muscle's chamber [Pa/s], with the volume of a braided muscle [m^3].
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
    inflation_weight,
    net_force_of_terms,
    net_muscle_force,
    pressure_for_net_force,
    pressure_terms,
    spring_coefficients,
)
from .pneumatics import (
    P_ATM,
    R_AIR,
    R_LAM,
    RHO0,
    T0,
    braided_muscle_volume,
    chamber_pressure_rate,
    chamber_volume,
    chamber_volume_slope,
    iso6358_mass_flow,
    rest_braid_angle,
    sonic_conductance,
    valve_mass_flow,
)

__all__ = [
    "COEFFICIENT_KEYS",
    "COEFFICIENT_UNITS",
    "DAMPING_RULES",
    "FILE_FORMAT",
    "P_ATM",
    "RHO0",
    "R_AIR",
    "R_LAM",
    "T0",
    "TABLE1",
    "TABLE1_PRINTED",
    "CoefficientSet",
    "braided_muscle_volume",
    "chamber_pressure_rate",
    "chamber_volume",
    "chamber_volume_slope",
    "coefficients_argument",
    "damping_coefficients",
    "file_sha256",
    "inflation_weight",
    "iso6358_mass_flow",
    "load_coefficients",
    "net_force_of_terms",
    "net_muscle_force",
    "pressure_for_net_force",
    "pressure_terms",
    "resolve_coefficients",
    "rest_braid_angle",
    "save_coefficients",
    "sonic_conductance",
    "spring_breakpoint",
    "spring_coefficients",
    "valve_mass_flow",
]
