"""Pressure limits shared by every controller."""

from __future__ import annotations

from ._block import Bound

__all__ = ["PRESSURE_BOUNDS", "P_MAX_DEFAULT", "P_MIN_DEFAULT", "VALID_PRESSURE_RANGE"]

#: Default lower pressure limit of every controller [Pa].
P_MIN_DEFAULT = 0.0
#: Default upper pressure limit of every controller [Pa].
P_MAX_DEFAULT = 600e3
#: Pressure band [Pa] over which Table 1 was identified: F > 0 above about
#: 144 kPa, positive inflation damping below about 418 kPa.
VALID_PRESSURE_RANGE = (150e3, 420e3)

PRESSURE_BOUNDS = {
    "P_min": Bound("lower pressure limit P_min", "Pa", lower=0.0),
    "P_max": Bound("upper pressure limit P_max", "Pa", lower=0.0, lower_open=True),
}
