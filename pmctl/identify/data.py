"""Measurements in: columns by name, lab units to SI, and checks that name the bad line.

Every fit reads its data through :func:`read_table` (or :func:`read_measurements`,
which returns its columns only), which takes what a lab has at hand: a pandas
DataFrame, a mapping of equal-length arrays, or the path of a text file with a
header row. Columns have default names (``t`` [s], ``P`` [Pa], ``x`` [m], ``F``
[N]); ``columns={"P": "p_kpa"}`` maps a quantity to another column name and
``units={"P": "kPa", "x": "mm"}`` declares the unit it was recorded in.

Lab files are read as lab software writes them, without pandas:

* the **separator** (comma, semicolon, tab, ``|`` or runs of spaces) is detected
  from the header and the first rows, and the **decimal mark** with it: a comma
  when the separator is not one and the numbers are written ``1,25``;
* the **encoding**: UTF-8, with or without a byte-order mark, else Windows-1252
  (Latin-1), whose ``°`` and ``µ`` lab headers carry;
* **comment lines** (starting with ``#`` unless ``comment=`` says otherwise) and
  blank lines are skipped wherever they are; a header written as a comment
  (``# t,P,x``, as ``numpy.savetxt`` writes it) is taken as the header when
  the first uncommented line holds numbers; ``skiprows`` skips a preamble of
  any other form;
* errors name the file and its **line number** as an editor shows it (from 1,
  every line counted: preamble, comments, blank lines and the header), and a
  missing column lists the file's header.

A pressure sensor that reads slightly below zero at 0 bar is accepted down to
:data:`NEGATIVE_GAUGE_TOLERANCE` below zero, with a warning; ``P_offset`` removes
the offset. Magnitudes that no muscle test gives in the declared unit (a
contraction of 5 m: millimetres declared as metres) warn and name the unit that
would make them plausible (:data:`PLAUSIBLE`).
"""

from __future__ import annotations

import csv
import math
import os
import re
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["NEGATIVE_GAUGE_TOLERANCE", "PLAUSIBLE", "PRESSURE_LIMIT", "QUANTITIES",
           "READ_OPTIONS", "UNITS", "Measurements", "read_measurements", "read_table"]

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

#: How far below zero a gauge pressure may read and still be accepted [Pa]: 5 kPa,
#: 0.5 % of a 1 MPa (10 bar) sensor's full scale, a common zero-offset specification of
#: piezoresistive gauge sensors. A reading down to this is a sensor offset at 0 bar (the
#: muscle is slack there anyway, far below its force threshold); one further below is
#: a wrong unit or a broken sensor and an error.
NEGATIVE_GAUGE_TOLERANCE = 5e3

#: Magnitudes a muscle test gives [SI], per quantity, as (low, high, typical) of what is
#: checked: the largest pressure [Pa]; the largest absolute contraction [m] (a record
#: whose contraction is constant is not checked); the largest absolute force [N]; the
#: median time step [s] (no lower bound). Outside, :func:`read_table` warns and names
#: the unit that would bring the value inside, nearest the typical one.
PLAUSIBLE = {"P": (2e3, 1e6, 3e5), "x": (1e-5, 0.5, 2e-2), "F": (0.5, 20e3, 200.0),
             "t": (0.0, 10.0, 1e-3)}

#: Keywords of :func:`read_table` that a fit passes through to it for every source.
READ_OPTIONS = ("sep", "decimal", "comment", "encoding", "skiprows", "P_offset")

#: Separators tried when ``sep`` is None, in order of preference when several fit;
#: runs of spaces and tabs (``r"\s+"``) come last.
_SEPARATORS = ("\t", ";", "|", ",")
_WHITESPACE = r"\s+"
#: Rows after the header that the separator is detected from.
_SAMPLE_ROWS = 20
_COMMA_NUMBER = re.compile(r"^\s*[+-]?(\d+,\d*|,\d+)([eE][+-]?\d+)?\s*$")
_LINE_BREAK = re.compile(r"\r\n|\r|\n")
_HERE = os.path.dirname(os.path.abspath(__file__))


@dataclass(frozen=True, eq=False)
class Measurements:
    r"""What :func:`read_table` read: the columns in SI units and where each row came from.

    Parameters
    ----------
    columns : dict
        ``{quantity: numpy.ndarray}`` in SI units (``t`` [s], ``P`` [Pa],
        ``x`` [m], ``F`` [N]), all of the same length; the pressure with
        ``P_offset`` subtracted.
    source : str
        ``"file <path>"``, ``"DataFrame"`` or ``"mapping"``.
    lines : numpy.ndarray
        For a file, the line of each row (from 1, every line of the file
        counted); for a DataFrame or a mapping, the row index (from 0).
    header : tuple of str
        The file's column names (stripped of spaces and quotes) or the
        table's, in their order.
    names : dict
        The column read for each quantity.
    units : dict
        The unit each quantity was read in.
    P_offset : float, default 0.0
        The pressure offset subtracted [Pa]: the sensor's reading at zero
        gauge pressure.
    sep, decimal, encoding : str or None
        For a file, the separator (``r"\s+"`` for runs of spaces and tabs),
        the decimal mark and the encoding it was read with; None otherwise.
    """

    columns: dict = field(repr=False)
    source: str
    lines: np.ndarray = field(repr=False)
    header: tuple
    names: dict
    units: dict
    P_offset: float = 0.0
    sep: str | None = None
    decimal: str | None = None
    encoding: str | None = None

    def __getitem__(self, quantity):
        """The column of ``quantity`` in SI units.

        Parameters
        ----------
        quantity : str
            ``"t"``, ``"P"``, ``"x"`` or ``"F"``.

        Returns
        -------
        numpy.ndarray
            The column.
        """
        return self.columns[quantity]

    def where(self, index):
        """Where row ``index`` came from, as the errors write it.

        Parameters
        ----------
        index : int
            Position of the row in the columns (from 0).

        Returns
        -------
        str
            ``"file <path>, line <n>"`` or ``"mapping, row <n>"``.
        """
        if self.source.startswith("file "):
            return f"{self.source}, line {int(self.lines[index])}"
        return f"{self.source}, row {int(self.lines[index])}"


@dataclass(frozen=True, eq=False)
class _Table:
    """Raw columns of a source, before conversion."""

    columns: dict                  # {name: sequence}
    source: str
    lines: np.ndarray
    header: tuple
    header_line: int | None = None
    sep: str | None = None
    decimal: str | None = None     # as given (None: detect when converting)
    encoding: str | None = None
    sep_note: str = ""

    @property
    def is_file(self):
        return self.header_line is not None

    def at(self, index):
        """``line n`` or ``row n``."""
        return f"{'line' if self.is_file else 'row'} {int(self.lines[index])}"

    @property
    def prefix(self):
        return f"{self.source}: " if self.is_file else ""


def _warn(message):
    """A UserWarning pointing at the first caller outside pmctl.identify."""
    level, frame = 1, sys._getframe(0)
    while frame.f_back is not None and os.path.dirname(
            os.path.abspath(frame.f_code.co_filename)) == _HERE:
        frame, level = frame.f_back, level + 1
    warnings.warn(message, UserWarning, stacklevel=level)


def _check_mapping(mapping, valid, what):
    mapping = dict(mapping or {})
    unknown = [k for k in mapping if k not in valid]
    if unknown:
        raise ValueError(f"{what} has unknown quantity {unknown[0]!r}; quantities are "
                         f"{', '.join(valid)}")
    return mapping


def _table_of(data, options):
    """The raw table of ``data``; file options apply to files only."""
    if isinstance(data, (str, Path)):
        return _read_file(Path(data), **options)
    if hasattr(data, "columns") and hasattr(data, "__getitem__"):      # a pandas DataFrame
        columns = {str(c): data[c].to_numpy() for c in data.columns}
        source = "DataFrame"
    elif isinstance(data, Mapping):
        columns, source = {str(k): v for k, v in data.items()}, "mapping"
    else:
        raise ValueError("data must be a pandas DataFrame, a mapping of equal-length arrays or "
                         f"the path of a text file, got {type(data).__name__}")
    n = max((np.size(v) for v in columns.values()), default=0)
    return _Table(columns, source, np.arange(n), tuple(columns))


# -- files ---------------------------------------------------------------------------------


def _decode(path, raw, encoding):
    if encoding is not None:
        try:
            text = raw.decode(encoding)
        except LookupError:
            raise ValueError(f"unknown encoding {encoding!r} for file {path}") from None
        except UnicodeDecodeError as exc:
            line = raw[:exc.start].count(b"\n") + 1
            raise ValueError(f"file {path}, line {line}: not valid {encoding} (byte "
                             f"{raw[exc.start]:#04x}); pass encoding='cp1252' (Latin-1) or "
                             "the encoding the file was written in") from None
        return text.lstrip("\ufeff"), encoding
    try:
        text = raw.decode("utf-8-sig")
        return text, "utf-8-sig" if raw.startswith(b"\xef\xbb\xbf") else "utf-8"
    except UnicodeDecodeError:
        pass
    try:
        return raw.decode("cp1252"), "cp1252"
    except UnicodeDecodeError:                     # five bytes cp1252 leaves undefined
        return raw.decode("latin-1"), "latin-1"


def _split(line, sep, columns=1):
    """Cells of one line (quotes honoured), trailing empty cells dropped down to ``columns``.

    A trailing separator (``1,2,3,``) gives no column; an empty last cell of a
    row that has no more than the header's ``columns`` is a missing value, kept.
    """
    if sep == _WHITESPACE:
        return line.split()
    cells = (line.split(sep) if '"' not in line
             else next(csv.reader([line], delimiter=sep, skipinitialspace=True)))
    while len(cells) > max(columns, 1) and not cells[-1].strip():
        cells.pop()
    return cells


def _is_number(cell):
    try:
        float(cell.strip().replace(",", "."))
    except ValueError:
        return False
    return True


def _detect_separator(sample):
    """Separator from the header and the first rows, and a note when it was a guess.

    A candidate splits the header into n > 1 cells; its score is the share of the
    sampled rows it splits into n too. The best candidate scoring more than a half is
    taken, :class:`csv.Sniffer`'s answer first among equals, then the order of
    ``_SEPARATORS`` and whitespace (one bad row does not hide the separator).
    """
    header, rows = sample[0], sample[1:]

    def score(sep):
        n = len(_split(header, sep))
        if n < 2:
            return -1.0
        return sum(len(_split(row, sep)) == n for row in rows) / len(rows) if rows else 1.0

    candidates = [*_SEPARATORS, _WHITESPACE]
    try:
        sniffed = csv.Sniffer().sniff("\n".join(sample), delimiters="".join(_SEPARATORS))
        candidates.insert(0, sniffed.delimiter)
    except csv.Error:
        pass
    scores = [score(sep) for sep in candidates]
    best = max(scores)
    if best > 0.5:
        return candidates[scores.index(best)], ""
    return ",", ("the separator could not be detected from the first lines (they do not "
                 "split into the same number of cells), so a comma was assumed: pass sep=...")


def _describe_sep(sep):
    return {"\t": "tab", _WHITESPACE: "whitespace"}.get(sep, repr(sep))


def _file_options(sep, decimal, comment, skiprows):
    """The separator, the comment prefix and the lines to skip, checked."""
    if sep is not None and sep in (" ", _WHITESPACE):
        sep = _WHITESPACE
    elif sep is not None and not (isinstance(sep, str) and len(sep) == 1 and sep not in "\"\r\n"):
        raise ValueError(f"sep must be one character (',', ';', '\\t', '|'), ' ' or r'\\s+' "
                         f"for runs of spaces and tabs, or None to detect it; got {sep!r}")
    if decimal not in (None, ".", ","):
        raise ValueError(f"decimal must be '.', ',' or None to detect it, got {decimal!r}")
    if sep == "," and decimal == ",":
        raise ValueError("sep and decimal cannot both be ','")
    if comment is not None and not (isinstance(comment, str) and comment.strip()):
        raise ValueError(f"comment must be a non-empty prefix such as '#' or '%', got "
                         f"{comment!r}")
    prefix = "#" if comment is None else comment.strip()
    skip = 0 if skiprows is None else skiprows
    if isinstance(skip, bool) or not isinstance(skip, (int, np.integer)) or skip < 0:
        raise ValueError(f"skiprows must be a number of lines >= 0, got {skiprows!r}")
    return sep, prefix, int(skip)


def _read_file(path, *, sep, decimal, comment, encoding, skiprows):
    """Header and columns of a text file, as lists of strings (converted later)."""
    sep, prefix, skip = _file_options(sep, decimal, comment, skiprows)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    text, encoding = _decode(path, raw, encoding)
    lines = _LINE_BREAK.split(text)
    if lines and lines[-1] == "":
        lines.pop()
    source = f"file {path}"

    def skipped(line):
        stripped = line.strip()
        return not stripped or stripped.startswith(prefix)

    h, last_comment = skip, None
    while h < len(lines) and skipped(lines[h]):
        if lines[h].strip():
            last_comment = h
        h += 1
    if h >= len(lines):
        raise ValueError(f"{source} has no header row naming the columns (its {len(lines)} "
                         f"lines are {'skipped, ' if skip else ''}comments or blank)")
    data_at = [i for i in range(h + 1, len(lines)) if not skipped(lines[i])]
    sample = [lines[h]] + [lines[i] for i in data_at[:_SAMPLE_ROWS]]
    note = ""
    if sep is None:
        sep, note = _detect_separator(sample)
    header = _split(lines[h], sep)
    if all(_is_number(cell) for cell in header):
        commented = (None if last_comment is None
                     else _split(lines[last_comment].strip()[len(prefix):], sep))
        if commented is None or len(commented) != len(header):
            raise ValueError(f"{source}, line {h + 1}: the first row holds numbers, not column "
                             "names; the file needs a header row naming the columns")
        header, data_at, h = commented, [h, *data_at], last_comment
    header = tuple(cell.strip().strip("\"'").strip().lstrip("\ufeff") for cell in header)
    rows = []
    for i in data_at:
        cells = _split(lines[i], sep, len(header))
        if len(cells) != len(header):
            hint = _preamble_hint(lines, h, skipped) if len(cells) > len(header) else ""
            raise ValueError(f"{source}, line {i + 1}: {len(cells)} values for {len(header)} "
                             f"columns (header on line {h + 1}, separator "
                             f"{_describe_sep(sep)}{'; ' + note if note else ''}){hint}")
        rows.append(cells)
    table = {name: [row[j] for row in rows] for j, name in enumerate(header)}
    return _Table(table, source, np.array(data_at, dtype=int) + 1, header, header_line=h + 1,
                  sep=sep, decimal=decimal, encoding=encoding, sep_note=note)


def _preamble_hint(lines, h, skipped):
    """Advice when the line taken as the header may be a preamble.

    The skiprows from which the lines split alike, if such a line follows within 100.
    """
    for k in range(h + 1, min(len(lines), h + 100)):
        sample = [line for line in lines[k:k + 4 * _SAMPLE_ROWS] if not skipped(line)]
        if not skipped(lines[k]) and not _detect_separator(sample[:_SAMPLE_ROWS + 1])[1]:
            return (f"; the lines from line {k + 1} on split alike: a preamble above the "
                    f"header? pass skiprows={k}")
    return ""


def _file_decimal(table, names):
    """The decimal mark of a file: as given, or detected.

    ',' when the separator is not one and a cell of the columns read is written with
    a decimal comma, else '.'.
    """
    if table.decimal is not None:
        return table.decimal
    if table.sep != ",":
        for name in names:
            if any(_COMMA_NUMBER.match(cell) for cell in table.columns[name] if "," in cell):
                return ","
    return "."


# -- conversion and checks -----------------------------------------------------------------


def _as_floats(table, column, decimal):
    values = table.columns[column]
    if table.is_file:
        cells = [c.strip().replace(",", ".") for c in values] if decimal == "," else values
        try:
            return np.asarray(cells, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            for i, cell in enumerate(cells):
                try:
                    float(cell)
                except ValueError:
                    hint = (" (a decimal comma? pass decimal=',')"
                            if decimal == "." and _COMMA_NUMBER.match(values[i])
                            else f" ({table.sep_note})" if table.sep_note else "")
                    what = ("empty (a missing value: fill it or leave the row out)"
                            if not str(values[i]).strip() else f"not a number: {values[i]!r}")
                    raise ValueError(f"{table.source}, line {table.lines[i]}, column "
                                     f"{column!r}: {what}{hint}") from None
            raise
    try:
        return np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        for row, value in enumerate(values):
            try:
                float(value)
            except (TypeError, ValueError):
                raise ValueError(f"column {column!r} of the {table.source} is not a number at "
                                 f"row {row}: {value!r}") from None
        raise


def _guess_column(quantity, header, taken):
    """A header cell that looks like ``quantity`` (its symbol first, or its name in it)."""
    word = QUANTITIES[quantity][0]
    for name in header:
        low = name.lower()
        if name in taken:
            continue
        if re.match(rf"{quantity.lower()}(?![a-z])", low) or word in low:
            return name
    return None


def _missing(table, quantity, column, names):
    listed = ", ".join(map(repr, table.header)) or "none"
    where = (f"its header (line {table.header_line}) has {listed}" if table.is_file
             else f"columns are {listed}")
    guess = _guess_column(quantity, table.header, set(names.values()))
    example = repr(guess) if guess is not None else "'<a column of the header>'"
    note = f" ({table.sep_note})" if table.sep_note else ""
    return ValueError(f"missing column {column!r} ({QUANTITIES[quantity][0]}) in the "
                      f"{table.source}; {where}: name the column with "
                      f"columns={{{quantity!r}: {example}}}{note}")


def _plausible_unit(quantity, value, unit):
    """The unit that would bring ``value`` (read in ``unit``) inside PLAUSIBLE, or None."""
    low, high, typical = PLAUSIBLE[quantity]
    best, distance = None, math.inf
    for other, factor in UNITS[quantity].items():
        if other == unit:
            continue
        converted = value / UNITS[quantity][unit] * factor
        if low < converted <= high and abs(math.log(converted / typical)) < distance:
            best, distance = other, abs(math.log(converted / typical))
    return best


def _advice(quantity, value, unit):
    other = _plausible_unit(quantity, value, unit) if value > 0 else None
    if other is None:
        return f"check the unit declared in units= (now {unit!r})"
    return f"it looks like {other}: pass units={{{quantity!r}: {other!r}}}"


def _zero_offset(P):
    """The median of the readings within NEGATIVE_GAUGE_TOLERANCE of zero [Pa], else 0."""
    zero = np.abs(P) <= NEGATIVE_GAUGE_TOLERANCE
    return float(np.median(P[zero])) if zero.any() else 0.0


def _check_pressure(P, table, column, unit, offset_given):
    low, high = PRESSURE_LIMIT
    tol = NEGATIVE_GAUGE_TOLERANCE
    outside = (P < low - tol) | (P > high)
    if outside.any():
        i = int(np.argmax(outside))
        advice = ""
        if P[i] > high:
            other = _plausible_unit("P", float(np.max(P)), unit)
            advice = f"; recorded in {other}? pass units={{'P': {other!r}}}" if other else ""
        raise ValueError(f"{table.prefix}pressure column {column!r} must lie within "
                         f"{low:g}-{high / 1e6:g} MPa (gauge; down to {-tol / 1e3:g} kPa is "
                         f"accepted as a sensor offset) after conversion from {unit}; "
                         f"{table.at(i)} is {P[i]:.6g} Pa{advice}")
    negative = P < low
    if negative.any() and not offset_given:
        i = int(np.argmin(P))
        _warn(f"{table.prefix}pressure column {column!r} reads below 0 gauge at "
              f"{int(negative.sum())} points, the lowest {P[i]:.6g} Pa ({table.at(i)}): "
              f"accepted as the sensor's offset (within {tol / 1e3:g} kPa of zero); "
              "P_offset='auto' removes the offset read at 0 bar, P_offset=<reading at 0 "
              "gauge [Pa]> a known one")
    top = float(np.max(P))
    if top < PLAUSIBLE["P"][0]:
        _warn(f"{table.prefix}pressure column {column!r} is declared in {unit} but never "
              f"exceeds {top:g} Pa; {_advice('P', top, unit)}")


def _check_plausible(out, table, names, units):
    """Warn about contraction, force and time steps no muscle test gives in their unit."""
    checks = []
    if "x" in out and np.ptp(out["x"]) > 0:
        checks.append(("x", float(np.max(np.abs(out["x"]))), "contraction", "m",
                       "the largest absolute contraction"))
    if "F" in out:
        checks.append(("F", float(np.max(np.abs(out["F"]))), "force", "N",
                       "the largest absolute force"))
    if "t" in out and out["t"].size > 1:
        checks.append(("t", float(np.median(np.diff(out["t"]))), "time", "s",
                       "the median time step"))
    for quantity, value, what, si, described in checks:
        low, high, _ = PLAUSIBLE[quantity]
        if (quantity != "t" and value < low) or value > high:
            unit = units.get(quantity, si)
            _warn(f"{table.prefix}{what} column {names[quantity]!r} is declared in {unit}: "
                  f"{described} is {value:.6g} {si}, which no muscle test gives "
                  f"(expected {low:g}-{high:g} {si}); {_advice(quantity, value, unit)}")


def _offset_setting(P_offset):
    if P_offset is None or P_offset == "auto":
        return P_offset
    number = isinstance(P_offset, (int, float, np.floating, np.integer))
    if isinstance(P_offset, bool) or not number or not math.isfinite(P_offset):
        raise ValueError(f"P_offset must be None, 'auto' or the sensor's reading at zero gauge "
                         f"pressure [Pa], got {P_offset!r}")
    return float(P_offset)


def read_table(data, *, required=("t", "P", "x"), columns=None, units=None, min_rows=2,
               sep=None, decimal=None, comment=None, encoding=None, skiprows=None,
               P_offset=None):
    r"""Read measured columns in SI units, checked, with where each row came from.

    Parameters
    ----------
    data : pandas.DataFrame, mapping or str
        The measurements: a DataFrame, a mapping of equal-length arrays, or
        the path of a text file with a header row naming the columns (module
        notes).
    required : tuple of str, default ("t", "P", "x")
        Quantities to read, from ``t`` [s], ``P`` [Pa], ``x`` [m], ``F`` [N].
    columns : mapping, optional
        Column name per quantity when it is not the quantity's own name
        (``{"P": "pressure_kPa"}``); a file's names are stripped of spaces and
        quotes.
    units : mapping, optional
        Unit per quantity when it is not SI: ``t`` in s or ms; ``P`` in Pa,
        kPa, MPa, bar or psi (gauge); ``x`` in m, mm or um; ``F`` in N or kN.
    min_rows : int, default 2
        Fewest rows accepted (a fit passes the number of its coefficients).
    sep : str, optional
        A file's separator: ``","``, ``";"``, ``"\t"``, ``"|"``, any other
        character, or ``" "`` (or ``r"\s+"``) for runs of spaces and tabs.
        Default: detected from the header and the first 20 rows (the first
        of tab, semicolon, ``|``, comma and whitespace that splits the header
        into several cells and most of those rows into as many; a comma, said
        in any error, when none does).
    decimal : {".", ","}, optional
        A file's decimal mark. Default: ``","`` when the separator is not a
        comma and a cell of the columns read is a number written with a
        comma (``1,25``), else ``"."``.
    comment : str, optional
        Prefix of a file's comment lines, skipped wherever they are (before
        the header and between rows). Default ``"#"``; a header written as a
        comment line is used when the first uncommented line holds numbers.
    encoding : str, optional
        A file's encoding. Default: UTF-8 (a byte-order mark is dropped),
        else Windows-1252 when the bytes are not valid UTF-8.
    skiprows : int, optional
        Lines at the top of a file to skip before looking for the header.
    P_offset : float or "auto", optional
        The pressure sensor's reading at zero gauge pressure [Pa, after unit
        conversion], subtracted from every pressure. ``"auto"``: the median
        of the readings within :data:`NEGATIVE_GAUGE_TOLERANCE` of zero (the
        sensor vented, or a level held at 0 bar), 0 when there are none.
        Default None: no offset, and readings down to
        -:data:`NEGATIVE_GAUGE_TOLERANCE` are accepted with a warning.

    Returns
    -------
    Measurements
        ``columns`` in SI units, the file line (or row) of each row, the
        header, the pressure offset subtracted and how a file was read.

    Raises
    ------
    ValueError
        A missing column (the message lists the header), a value that is
        not a finite number, a row with another number of cells than the
        header, columns of unequal length, time not strictly increasing,
        fewer rows than ``min_rows``, or a pressure outside 0-1 MPa after
        conversion and offset (below -:data:`NEGATIVE_GAUGE_TOLERANCE`);
        the message names the column and the first bad line of a file
        (counted from 1) or row of a table (counted from 0).

    Warns
    -----
    UserWarning
        Pressures below zero within the tolerance (without ``P_offset``),
        and magnitudes outside :data:`PLAUSIBLE` for the declared unit (a
        pressure never above 2 kPa, a contraction above 0.5 m or below
        10 um, a force above 20 kN or below 0.5 N, time steps above 10 s),
        naming the unit that would make them plausible.

    Notes
    -----
    The options ``sep``, ``decimal``, ``comment``, ``encoding`` and
    ``skiprows`` apply to files; for a DataFrame or a mapping they are
    ignored. ``P_offset`` applies to every source.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from pmctl.identify.data import read_table
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "rig.csv"
    >>> _ = path.write_text("# rig 3\nt;P;x\n0;-1,3;0\n0,5;250;5,5\n1;300;7,25\n")
    >>> table = read_table(path, units={"P": "kPa", "x": "mm"}, P_offset="auto")
    >>> table.sep, table.decimal, table.P_offset, table.lines.tolist()
    (';', ',', -1300.0, [3, 4, 5])
    >>> table["P"].tolist(), table["x"].tolist()
    ([0.0, 251300.0, 301300.0], [0.0, 0.0055, 0.00725])
    """
    columns = _check_mapping(columns, QUANTITIES, "columns")
    units = _check_mapping(units, QUANTITIES, "units")
    offset_setting = _offset_setting(P_offset)
    names = {q: columns.get(q, q) for q in required}
    table = _table_of(data, {"sep": sep, "decimal": decimal, "comment": comment,
                             "encoding": encoding, "skiprows": skiprows})
    for quantity, column in names.items():
        if column not in table.columns:
            raise _missing(table, quantity, column, names)
        unit = units.get(quantity, QUANTITIES[quantity][1])
        if unit not in UNITS[quantity]:
            raise ValueError(f"unit of {QUANTITIES[quantity][0]} column {column!r} must be one "
                             f"of {', '.join(UNITS[quantity])}, got {unit!r}")
    decimal = _file_decimal(table, names.values()) if table.is_file else None
    out = {}
    for quantity, column in names.items():
        unit = units.get(quantity, QUANTITIES[quantity][1])
        values = _as_floats(table, column, decimal)
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            if table.is_file:
                raise ValueError(f"{table.source}, {table.at(i)}, column {column!r}: not a "
                                 f"finite number: {table.columns[column][i]!r}")
            raise ValueError(f"column {column!r} has a non-finite value at row {i}: "
                             f"{values[i]!r}")
        out[quantity] = values * UNITS[quantity][unit]
    first = next(iter(out))
    n = out[first].size
    for quantity, values in out.items():
        if values.size != n:
            raise ValueError(f"columns must have equal lengths: {names[quantity]!r} has "
                             f"{values.size} rows, {names[first]!r} has {n}")
    if n < min_rows:
        raise ValueError(f"{table.prefix}{n} rows of data; at least {min_rows} are needed")
    if "t" in out:
        step = np.diff(out["t"])
        if np.any(step <= 0.0):
            i = int(np.argmax(step <= 0.0)) + 1
            raise ValueError(f"{table.prefix}time column {names['t']!r} must be strictly "
                             f"increasing: {table.at(i)} ({out['t'][i]:g} s) is not after "
                             f"{table.at(i - 1)}")
    offset = 0.0
    if "P" in out:
        raw = out["P"]
        offset = (_zero_offset(raw) if offset_setting == "auto"
                  else float(offset_setting or 0.0))
        out["P"] = raw - offset if offset else raw
        _check_pressure(out["P"], table, names["P"], units.get("P", "Pa"),
                        offset_setting is not None)
    _check_plausible(out, table, names, units)
    return Measurements(out, table.source, table.lines[:n], table.header,
                        {q: names[q] for q in out},
                        {q: units.get(q, QUANTITIES[q][1]) for q in out}, offset, table.sep,
                        decimal, table.encoding)


def read_measurements(data, *, required=("t", "P", "x"), columns=None, units=None,
                      min_rows=2, sep=None, decimal=None, comment=None, encoding=None,
                      skiprows=None, P_offset=None):
    r"""Read measured columns in SI units, checked.

    The columns of :func:`read_table`, which also tells where each row came
    from and the pressure offset it subtracted.

    Parameters
    ----------
    data : pandas.DataFrame, mapping or str
        The measurements: a DataFrame, a mapping of equal-length arrays, or
        the path of a text file whose first row (after comments) names the
        columns.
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
    sep, decimal, comment, encoding, skiprows : optional
        How a file is read (default: detected); see :func:`read_table`.
    P_offset : float or "auto", optional
        The pressure sensor's reading at zero gauge pressure [Pa],
        subtracted; see :func:`read_table`.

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
        message names the column and the first bad line of a file (counted
        from 1, as an editor does) or row of a table (counted from 0).

    Warns
    -----
    UserWarning
        When a pressure declared in Pa never exceeds 2000 Pa (it looks like
        kPa), and for the other implausible magnitudes and slightly negative
        pressures of :func:`read_table`.

    Examples
    --------
    >>> from pmctl.identify import read_measurements
    >>> data = read_measurements({"t": [0, 1, 2], "p": [200, 250, 300], "x": [5, 6, 7]},
    ...                          columns={"P": "p"}, units={"P": "kPa", "x": "mm"})
    >>> data["P"].tolist(), data["x"].tolist()
    ([200000.0, 250000.0, 300000.0], [0.005, 0.006, 0.007])
    """
    return dict(read_table(data, required=required, columns=columns, units=units,
                           min_rows=min_rows, sep=sep, decimal=decimal, comment=comment,
                           encoding=encoding, skiprows=skiprows, P_offset=P_offset).columns)
