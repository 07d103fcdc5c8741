"""Table 1 of the paper: the phenomenological coefficient sets, in SI units.

The paper prints Table 1 with powers of ten pulled into the row labels
(``F0 (x 10^2)``, ``F1 (x 10^-6)``, ...). Read in SI units (position in m,
velocity in m/s, pressure in Pa, force in N) they give a muscle force of
about 290 N at 400 kPa, which is what a muscle of this kind produces.

Keys of every coefficient mapping (SI units):

========  ============  ====================================================
key       unit          meaning
========  ============  ====================================================
``F0``    N             contractile force offset, F(P) = F0 + F1 P (eq. 16)
``F1``    N/Pa          contractile force gain
``Km0``   N/m           spring offset below the breakpoint P* (eq. 13)
``Km1``   N/(m Pa)      spring gain below P*
``Kn0``   N/m           spring offset above P*
``Kn1``   N/(m Pa)      spring gain above P*
``B0i``   N s/m         damping offset while inflating (eq. 14)
``B1i``   N s/(m Pa)    damping gain while inflating
``B0d``   N s/m         damping offset while deflating (eq. 15)
``B1d``   N s/(m Pa)    damping gain while deflating
========  ============  ====================================================

The two spring rows of Table 1, ``Km`` and ``Kn``, are the two pieces of one
continuous piecewise-linear spring law K(P); they meet at the breakpoint
P* = (Km0 - Kn0) / (Kn1 - Km1), about 224.8 kPa for every set. Another muscle
may need one line only: a set whose two lines are equal (Km0 = Kn0, Km1 = Kn1)
is a one-range law with no breakpoint, valid wherever a set is.

``C1`` and ``C2`` are defined by the paper as 0.9 C and 1.1 C, and are built
that way here. The printed table rounds them, and its C2 entry of ``B0d``
(-2.51) is a misprint for 1.1 x -3.19 = -3.509; :data:`TABLE1_PRINTED` keeps
the table exactly as printed for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

__all__ = [
    "COEFFICIENT_KEYS",
    "COEFFICIENT_UNITS",
    "TABLE1",
    "TABLE1_PRINTED",
    "resolve_coefficients",
    "spring_breakpoint",
]

#: The keys of a coefficient mapping, in the order of Table 1.
COEFFICIENT_KEYS = ("F0", "F1", "Km0", "Km1", "Kn0", "Kn1", "B0i", "B1i", "B0d", "B1d")

#: SI unit of each coefficient (the table above).
COEFFICIENT_UNITS: Mapping[str, str] = MappingProxyType({
    "F0": "N", "F1": "N/Pa", "Km0": "N/m", "Km1": "N/(m Pa)", "Kn0": "N/m", "Kn1": "N/(m Pa)",
    "B0i": "N s/m", "B1i": "N s/(m Pa)", "B0d": "N s/m", "B1d": "N s/(m Pa)",
})

_C = {
    "F0": -1.0336e2,
    "F1": 719.75e-6,
    "Km0": 1.5010e4,
    "Km1": -5.703e-2,
    "Kn0": 2.598e2,
    "Kn1": 0.858e-2,
    "B0i": 52.08,
    "B1i": -124.5e-6,
    "B0d": -3.19,
    "B1d": 90.22e-6,
}


def _frozen(values: Mapping[str, float]) -> Mapping[str, float]:
    return MappingProxyType(dict(values))


#: Table 1 in SI units: ``"C"`` (the identified set) and the perturbed sets
#: ``"C1"`` = 0.9 C and ``"C2"`` = 1.1 C. Read-only.
TABLE1: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "C": _frozen(_C),
        "C1": _frozen({k: 0.9 * v for k, v in _C.items()}),
        "C2": _frozen({k: 1.1 * v for k, v in _C.items()}),
    }
)

#: Table 1 exactly as printed (rounded, with the C2 ``B0d`` misprint), in SI units.
TABLE1_PRINTED: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "C": _frozen(_C),
        "C1": _frozen(
            dict(zip(COEFFICIENT_KEYS, (
                -0.9302e2, 647.78e-6, 1.351e4, -5.133e-2, 2.338e2, 0.772e-2,
                46.87, -112.1e-6, -2.87, 81.20e-6,
            ), strict=True))
        ),
        "C2": _frozen(
            dict(zip(COEFFICIENT_KEYS, (
                -1.137e2, 791.73e-6, 1.651e4, -6.2733e-2, 2.8578e2, 0.9438e-2,
                57.29, -137.0e-6, -2.51, 99.24e-6,
            ), strict=True))
        ),
    }
)


def resolve_coefficients(coeffs: str | Mapping[str, float]) -> dict[str, float]:
    """Return a checked copy of a coefficient set.

    Parameters
    ----------
    coeffs : str or mapping
        A preset name of :data:`TABLE1` (``"C"``, ``"C1"``, ``"C2"``) or a
        mapping with exactly the keys of :data:`COEFFICIENT_KEYS`, in SI units.

    Returns
    -------
    dict
        A new ``{key: float}`` dict in the order of :data:`COEFFICIENT_KEYS`.

    Raises
    ------
    ValueError
        For an unknown preset, a missing or extra key, a non-finite value, or
        two distinct parallel spring lines (Km1 = Kn1 but Km0 != Kn0).

    Examples
    --------
    >>> from pmctl import resolve_coefficients
    >>> c = resolve_coefficients("C2")
    >>> round(c["F0"], 3)
    -113.696
    """
    if isinstance(coeffs, str):
        if coeffs not in TABLE1:
            raise ValueError(
                f"unknown coefficient preset {coeffs!r}: valid presets are "
                f"{', '.join(repr(k) for k in TABLE1)}"
            )
        return dict(TABLE1[coeffs])
    if not isinstance(coeffs, Mapping):
        raise ValueError(
            "coeffs must be a preset name ('C', 'C1', 'C2') or a mapping with keys "
            + ", ".join(COEFFICIENT_KEYS)
        )
    missing = [k for k in COEFFICIENT_KEYS if k not in coeffs]
    extra = [k for k in coeffs if k not in COEFFICIENT_KEYS]
    if missing or extra:
        raise ValueError(
            "coefficient mapping must have exactly the keys "
            + ", ".join(COEFFICIENT_KEYS)
            + (f"; missing: {', '.join(missing)}" if missing else "")
            + (f"; unexpected: {', '.join(map(str, extra))}" if extra else "")
        )
    out = {}
    for key in COEFFICIENT_KEYS:
        value = coeffs[key]
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"coefficient {key} must be a finite number, got {value!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"coefficient {key} must be finite, got {value}")
        out[key] = value
    spring_breakpoint(out)
    return out


_PARALLEL_SPRINGS = (
    "spring coefficients Km1 and Kn1 must differ unless the two spring lines are equal (Km0 = "
    "Kn0 and Km1 = Kn1, a one-range law): two distinct parallel lines never meet at a breakpoint "
    "pressure P*")


def spring_breakpoint(coeffs: Mapping[str, float]) -> float:
    """Pressure P* [Pa] where the two spring lines of Table 1 meet.

    Parameters
    ----------
    coeffs : mapping
        Coefficient set with at least ``Km0, Km1, Kn0, Kn1`` (SI units).

    Returns
    -------
    float or array
        P* = (Km0 - Kn0) / (Kn1 - Km1) in Pa. Below P* the spring law uses
        ``Km0 + Km1 P``, from P* up ``Kn0 + Kn1 P``; both give the same K at P*.
        A one-range spring law (the two lines equal, Km0 = Kn0 and Km1 = Kn1)
        has no breakpoint: P* = inf, and the ``Km`` line holds at every pressure.

    Raises
    ------
    ValueError
        If Km1 = Kn1 while Km0 != Kn0 (two distinct parallel lines never meet).

    Examples
    --------
    >>> from pmctl import TABLE1, spring_breakpoint
    >>> round(spring_breakpoint(TABLE1["C"]) / 1e3, 1)
    224.8
    >>> spring_breakpoint({"Km0": 2e3, "Km1": 1e-3, "Kn0": 2e3, "Kn1": 1e-3})
    inf
    """
    slope_gap = coeffs["Kn1"] - coeffs["Km1"]
    offset_gap = coeffs["Km0"] - coeffs["Kn0"]
    if isinstance(slope_gap, float) or np.ndim(slope_gap) == 0:   # one system: stay in floats
        if slope_gap != 0.0:
            return offset_gap / slope_gap
        if offset_gap == 0.0:
            return math.inf
        raise ValueError(_PARALLEL_SPRINGS)
    parallel = slope_gap == 0.0
    if not parallel.any():                      # the usual case, kept cheap for batch runs
        return offset_gap / slope_gap
    if np.any(parallel & (offset_gap != 0.0)):
        raise ValueError(_PARALLEL_SPRINGS)
    return np.where(parallel, np.inf, offset_gap / np.where(parallel, 1.0, slope_gap))

