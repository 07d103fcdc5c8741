"""Build-time checks of keyword arguments that are not numeric parameters."""

from __future__ import annotations

import math

import numpy as np

from ..model.laws import DAMPING_RULES


def check_choice(what: str, value, choices) -> str:
    """Return ``value`` if it is one of ``choices``, else raise a ValueError naming ``what``."""
    if value not in choices:
        raise ValueError(f"{what} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def check_damping(rule, *, pressure_rate=False) -> str:
    """Check an inflation/deflation damping rule name (``pressure_rate`` only where allowed)."""
    allowed = DAMPING_RULES if pressure_rate else tuple(r for r in DAMPING_RULES
                                                        if r != "pressure_rate")
    return check_choice("damping rule", rule, allowed)


def check_pressure_limits(local) -> None:
    """Raise unless the pressure limits satisfy 0 <= P_min < P_max [Pa]."""
    if not np.all(np.asarray(local["P_max"]) > np.asarray(local["P_min"])):
        raise ValueError(
            f"pressure limits must satisfy P_max > P_min, got P_min = {np.min(local['P_min']):g} "
            f"Pa and P_max = {np.min(local['P_max']):g} Pa"
        )


def check_positive(name, value, unit):
    """Return ``value`` as a float if it is finite and > 0, else raise a ValueError naming it."""
    try:
        ok = math.isfinite(float(value)) and float(value) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name} must be a finite number > 0 {unit}, got {value!r}")
    return float(value)
