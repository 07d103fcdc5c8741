"""Measurements in: columns by name, lab units to SI, and checks that name the bad row.

Every fit reads its data through :func:`read_measurements`, which takes what a
lab has at hand: a pandas DataFrame, a mapping of equal-length arrays, or the
path of a CSV file with a header row. Columns have default names (``t`` [s],
``P`` [Pa], ``x`` [m], ``F`` [N]); ``columns={"P": "p_kpa"}`` maps a quantity
to another column name and ``units={"P": "kPa", "x": "mm"}`` declares the unit
it was recorded in.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["PRESSURE_LIMIT", "QUANTITIES", "UNITS", "read_measurements"]

#: What each column holds and its SI unit.
QUANTITIES = {"t": ("time", "s"), "P": ("pressure", "Pa"), "x": ("contraction", "m"),
              "F": ("force", "N")}

#: Accepted units per quantity, as factors to SI.
UNITS = {
    "t": {"s": 1.0, "ms": 1e-3},
    "P": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "bar": 1e5, "psi": 6894.757293168361},
    "x": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
    "F": {"N": 1.0, "kN": 1e3},
}

#: Pressures a muscle model can be identified for [Pa]: 0 to 1 MPa (gauge).
PRESSURE_LIMIT = (0.0, 1e6)

#: A pressure column declared in Pa whose largest value is below this [Pa] was
#: almost certainly recorded in kPa.
_LOOKS_LIKE_KPA = 2000.0


def _check_mapping(name, mapping, valid, what):
    mapping = dict(mapping or {})
    unknown = [k for k in mapping if k not in valid]
    if unknown:
        raise ValueError(f"{what} has unknown quantity {unknown[0]!r}; quantities are "
                         f"{', '.join(valid)}")
    return mapping


def _table_of(data, wanted):
    """Raw columns ``{name: sequence}`` and a description of the source."""
    if isinstance(data, (str, Path)):
        return _read_csv(Path(data), wanted), f"file {data}"
    if hasattr(data, "columns") and hasattr(data, "__getitem__"):      # a pandas DataFrame
        return {str(c): data[c].to_numpy() for c in data.columns}, "DataFrame"
    if isinstance(data, Mapping):
        return dict(data), "mapping"
    raise ValueError("data must be a pandas DataFrame, a mapping of equal-length arrays or the "
                     f"path of a CSV file, got {type(data).__name__}")


def _read_csv(path, wanted):
    """Columns of a CSV file with a header row, as lists of strings (parsed later)."""
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not rows:
        raise ValueError(f"file {path} is empty (a header row naming the columns is needed)")
    header = [h.strip() for h in rows[0]]
    table = {name: [] for name in header}
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"file {path}, line {line}: {len(row)} values for "
                             f"{len(header)} columns")
        for name, cell in zip(header, row, strict=True):
            table[name].append(cell)
    return {k: v for k, v in table.items() if k in wanted}


def _as_floats(values, column, source):
    try:
        return np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        for row, value in enumerate(values):
            try:
                float(value)
            except (TypeError, ValueError):
                raise ValueError(f"column {column!r} of the {source} is not a number at row "
                                 f"{row}: {value!r}") from None
        raise


def read_measurements(data, *, required=("t", "P", "x"), columns=None, units=None,
                      min_rows=2):
    """Read measured columns in SI units, checked.

    Parameters
    ----------
    data : pandas.DataFrame, mapping or str
        The measurements: a DataFrame, a mapping of equal-length arrays, or
        the path of a CSV file whose first row names the columns.
    required : tuple of str, default ("t", "P", "x")
        Quantities to read, from ``t`` [s], ``P`` [Pa], ``x`` [m], ``F`` [N].
    columns : mapping, optional
        Column name per quantity when it is not the quantity's own name
        (``{"P": "pressure_kPa"}``).
    units : mapping, optional
        Unit per quantity when it is not SI: ``t`` in s or ms; ``P`` in Pa,
        kPa, MPa, bar or psi (gauge); ``x`` in m, mm or um; ``F`` in N or kN.
    min_rows : int, default 2
        Fewest rows accepted (a fit passes the number of its coefficients).

    Returns
    -------
    dict
        ``{quantity: numpy.ndarray}`` in SI units, all of the same length.

    Raises
    ------
    ValueError
        A missing column, a value that is not a finite number, columns of
        unequal length, time not strictly increasing, fewer rows than
        ``min_rows``, or a pressure outside 0-1 MPa after conversion; the
        message names the column and the first bad row (rows count from 0).

    Warns
    -----
    UserWarning
        When a pressure declared in Pa never exceeds 2000 Pa: it looks like kPa.

    Examples
    --------
    >>> from pmctl.identify import read_measurements
    >>> data = read_measurements({"t": [0, 1, 2], "p": [200, 250, 300], "x": [5, 6, 7]},
    ...                          columns={"P": "p"}, units={"P": "kPa", "x": "mm"})
    >>> data["P"].tolist(), data["x"].tolist()
    ([200000.0, 250000.0, 300000.0], [0.005, 0.006, 0.007])
    """
    columns = _check_mapping("columns", columns, QUANTITIES, "columns")
    units = _check_mapping("units", units, QUANTITIES, "units")
    names = {q: columns.get(q, q) for q in required}
    table, source = _table_of(data, set(names.values()))
    out = {}
    for quantity, column in names.items():
        if column not in table:
            raise ValueError(f"missing column {column!r} ({QUANTITIES[quantity][0]}) in the "
                             f"{source}; columns are {', '.join(map(repr, table)) or 'none'}")
        unit = units.get(quantity, QUANTITIES[quantity][1])
        if unit not in UNITS[quantity]:
            raise ValueError(f"unit of {QUANTITIES[quantity][0]} column {column!r} must be one "
                             f"of {', '.join(UNITS[quantity])}, got {unit!r}")
        values = _as_floats(table[column], column, source)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.argmax(bad))
            raise ValueError(f"column {column!r} has a non-finite value at row {row}: "
                             f"{values[row]!r}")
        out[quantity] = values * UNITS[quantity][unit]
    first = next(iter(out))
    n = out[first].size
    for quantity, values in out.items():
        if values.size != n:
            raise ValueError(f"columns must have equal lengths: {names[quantity]!r} has "
                             f"{values.size} rows, {names[first]!r} has {n}")
    if n < min_rows:
        raise ValueError(f"{n} rows of data; at least {min_rows} are needed")
    if "t" in out:
        step = np.diff(out["t"])
        if np.any(step <= 0.0):
            row = int(np.argmax(step <= 0.0)) + 1
            raise ValueError(f"time column {names['t']!r} must be strictly increasing: row "
                             f"{row} ({out['t'][row]:g} s) is not after row {row - 1}")
    if "P" in out:
        _check_pressure(out["P"], names["P"], units.get("P", "Pa"))
    return out


def _check_pressure(P, column, unit):
    low, high = PRESSURE_LIMIT
    outside = (P < low) | (P > high)
    if outside.any():
        row = int(np.argmax(outside))
        raise ValueError(f"pressure column {column!r} must lie within {low:g}-{high / 1e6:g} MPa "
                         f"(gauge) after conversion from {unit}; row {row} is {P[row]:.6g} Pa")
    if unit == "Pa" and P.max() < _LOOKS_LIKE_KPA:
        warnings.warn(f"pressure column {column!r} is declared in Pa but never exceeds "
                      f"{P.max():g} Pa; it looks like kPa: pass units={{'P': 'kPa'}}",
                      UserWarning, stacklevel=3)


