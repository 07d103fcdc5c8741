"""Measurements in: units, column names, lab files, and errors that name the bad line or row."""

import codecs
import inspect
import re

import numpy as np
import pandas as pd
import pytest

from pmctl.identify import read_measurements
from pmctl.identify.data import NEGATIVE_GAUGE_TOLERANCE, READ_OPTIONS, Measurements, read_table


def test_units_and_column_names_convert_to_si():
    data = read_measurements(
        {"time_ms": [0, 10, 20], "p_bar": [1.5, 2.0, 4.2], "x_mm": [1.0, 2.5, 4.0]},
        columns={"t": "time_ms", "P": "p_bar", "x": "x_mm"}, units={"t": "ms", "P": "bar",
                                                                    "x": "mm"})
    assert data["t"].tolist() == [0.0, 0.01, 0.02]
    assert data["P"] == pytest.approx([1.5e5, 2.0e5, 4.2e5], rel=1e-15)
    assert data["x"] == pytest.approx([1e-3, 2.5e-3, 4e-3], rel=1e-15)
    psi = read_measurements({"P": [50.0], "x": [0.0], "F": [1.0]}, required=("P", "x", "F"),
                            units={"P": "psi", "F": "kN"}, min_rows=1)
    assert psi["P"][0] == pytest.approx(50 * 6894.757293168361)      # 1 psi = 6894.757 Pa
    assert psi["F"][0] == 1000.0


def test_dataframe_mapping_and_csv_give_the_same_arrays(tmp_path):
    table = {"t": [0.0, 0.5, 1.0], "P": [200.0, 300.0, 250.0], "x": [0.01, 0.02, 0.015]}
    path = tmp_path / "run.csv"
    pd.DataFrame(table).to_csv(path, index=False)
    kw = {"units": {"P": "kPa"}}
    a = read_measurements(table, **kw)
    b = read_measurements(pd.DataFrame(table), **kw)
    c = read_measurements(path, **kw)
    for key in ("t", "P", "x"):
        assert a[key].tolist() == b[key].tolist() == c[key].tolist()


GOOD = {"t": [0.0, 0.1, 0.2, 0.3], "P": [2e5, 2.5e5, 3e5, 3.5e5], "x": [0.01, 0.02, 0.03, 0.04]}


@pytest.mark.parametrize(("change", "message"), [
    ({"P": None}, r"missing column 'P' \(pressure\)"),
    ({"x": [0.01, np.nan, 0.03, 0.04]}, r"column 'x' has a non-finite value at row 1"),
    ({"t": [0.0, 0.1, 0.1, 0.3]}, r"time column 't' must be strictly increasing: row 2"),
    ({"x": [0.01, 0.02, 0.03]}, r"columns must have equal lengths: 'x' has 3 rows, 't' has 4"),
    ({"P": [2e5, 2.5e5, 1.2e6, 3e5]}, r"pressure column 'P' must lie within 0-1 MPa .* row 2"),
    # below the -5 kPa a sensor offset is accepted to (NEGATIVE_GAUGE_TOLERANCE)
    ({"P": [2e5, -6e3, 3e5, 3e5]}, r"pressure column 'P' must lie within .* row 1"),
    ({"x": [0.01, "abc", 0.03, 0.04]}, r"column 'x' of the mapping is not a number at row 1"),
])
def test_bad_columns_name_the_column_and_the_first_bad_row(change, message):
    data = {k: v for k, v in {**GOOD, **change}.items() if v is not None}
    with pytest.raises(ValueError, match=message):
        read_measurements(data)


def test_too_few_rows_and_unknown_units_are_errors():
    with pytest.raises(ValueError, match="4 rows of data; at least 6 are needed"):
        read_measurements(GOOD, min_rows=6)
    with pytest.raises(ValueError, match="unit of pressure column 'P' must be one of Pa, kPa"):
        read_measurements(GOOD, units={"P": "atm"})
    with pytest.raises(ValueError, match="units has unknown quantity 'y'"):
        read_measurements(GOOD, units={"y": "m"})


def test_pressure_in_pa_that_looks_like_kpa_warns():
    with pytest.warns(UserWarning, match=r"looks like kPa: pass units=\{'P': 'kPa'\}"):
        read_measurements({**GOOD, "P": [200.0, 250.0, 300.0, 420.0]})


def test_csv_errors_name_the_file_and_line(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,P,x\n0,200000,0.01\n0.1,250000\n")
    with pytest.raises(ValueError, match=r"bad.csv, line 3: 2 values for 3 columns"):
        read_measurements(path)
    with pytest.raises(ValueError, match="cannot read"):
        read_measurements(tmp_path / "missing.csv")


# -- lab files: separators, decimal commas, encodings, comments, line numbers ---------------

#: The rows every lab file below holds: t [s], P [kPa], x [mm].
ROWS = [(0.0, 200.5, 1.25), (0.1, 250.0, 2.5), (0.2, 300.25, 3.75)]
T = [0.0, 0.1, 0.2]
P_PA = [200.5e3, 250e3, 300.25e3]
X_M = [1.25e-3, 2.5e-3, 3.75e-3]
KPA_MM = {"units": {"P": "kPa", "x": "mm"}}


def _write(path, text, encoding="utf-8"):
    path.write_bytes(text.encode(encoding))
    return path


def _rows(sep, decimal="."):
    return "".join(sep.join(f"{v:g}".replace(".", decimal) for v in row) + "\n" for row in ROWS)


def _assert_rows(table):
    assert table["t"].tolist() == T
    assert table["P"].tolist() == pytest.approx(P_PA, rel=1e-15)
    assert table["x"].tolist() == pytest.approx(X_M, rel=1e-15)


def test_semicolons_with_decimal_commas_are_detected(tmp_path):
    text = "t;P;x\n" + _rows(";", ",")
    assert "200,5" in text                                  # what a German locale writes
    table = read_table(_write(tmp_path / "rig.csv", text), **KPA_MM)
    assert (table.sep, table.decimal, table.encoding) == (";", ",", "utf-8")
    _assert_rows(table)
    assert table.lines.tolist() == [2, 3, 4]
    # what pandas writes with sep=";", decimal="," reads the same
    frame = pd.DataFrame(ROWS, columns=["t", "P", "x"])
    frame.to_csv(tmp_path / "pandas.csv", sep=";", decimal=",", index=False)
    _assert_rows(read_table(tmp_path / "pandas.csv", **KPA_MM))


@pytest.mark.parametrize(("sep", "expected"), [("\t", "\t"), ("|", "|"), (",", ","),
                                               ("   ", r"\s+")])
def test_other_separators_are_detected(tmp_path, sep, expected):
    table = read_table(_write(tmp_path / "rig.txt", sep.join("tPx") + "\n" + _rows(sep)),
                       **KPA_MM)
    assert (table.sep, table.decimal) == (expected, ".")
    _assert_rows(table)


def test_tab_separated_with_decimal_commas_and_an_explicit_separator(tmp_path):
    path = _write(tmp_path / "rig.tsv", "t\tP\tx\n" + _rows("\t", ","))
    _assert_rows(read_table(path, **KPA_MM))
    _assert_rows(read_table(path, sep="\t", decimal=",", **KPA_MM))
    # an explicit decimal wins, and the error says what to change
    with pytest.raises(ValueError, match=r"line 3, column 't': not a number: '0,1' \(a "
                                         r"decimal comma\? pass decimal=','\)"):
        read_table(path, decimal=".", **KPA_MM)


def test_an_empty_cell_is_a_missing_value_named_with_its_line(tmp_path):
    # lab software writes a missing value as an empty cell, the last one of a row too; a
    # trailing separator on every line (header included) is no column
    path = _write(tmp_path / "gap.csv", "t,P,x,\n0.0,100,1.0,\n0.1,120,,\n0.2,140,1.2,\n")
    with pytest.raises(ValueError, match=r"gap.csv, line 3, column 'x': empty \(a missing "
                                         r"value: fill it or leave the row out\)"):
        read_table(path, **KPA_MM)
    path = _write(tmp_path / "gap_inside.csv", "t,P,x\n0.0,100,1.0\n0.1,,1.1\n0.2,140,1.2\n")
    with pytest.raises(ValueError, match=r"line 3, column 'P': empty"):
        read_table(path, **KPA_MM)


def test_a_byte_order_mark_is_dropped(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(codecs.BOM_UTF8 + ("t,P,x\n" + _rows(",")).encode())
    table = read_table(path, **KPA_MM)
    assert table.header == ("t", "P", "x")
    assert table.encoding == "utf-8-sig"
    _assert_rows(table)
    _assert_rows(read_table(path, encoding="utf-8", **KPA_MM))     # explicit: BOM dropped too


def test_a_latin_1_header_with_degree_and_micro_signs(tmp_path):
    header = ["Zeit [s]", "Druck [°C]", "p (kPa) µ", "Weg [mm]"]
    rows = "".join(f"{t:g};21,5;{p:g};{x:g}\n".replace(".", ",") for t, p, x in ROWS)
    path = _write(tmp_path / "labview.csv", ";".join(header) + "\n" + rows, "cp1252")
    with pytest.raises(UnicodeDecodeError):
        path.read_text(encoding="utf-8")                          # not UTF-8: ° is 0xb0
    kw = {"columns": {"t": "Zeit [s]", "P": "p (kPa) µ", "x": "Weg [mm]"}, **KPA_MM}
    table = read_table(path, **kw)
    assert table.encoding == "cp1252"
    assert table.header == tuple(header)
    assert table.names == {"t": "Zeit [s]", "P": "p (kPa) µ", "x": "Weg [mm]"}
    _assert_rows(table)
    _assert_rows(read_table(path, encoding="latin-1", **kw))
    with pytest.raises(ValueError, match=r"line 1: not valid utf-8 \(byte 0xb0\); pass "
                                         r"encoding='cp1252'"):
        read_table(path, encoding="utf-8", **kw)


def test_comment_lines_and_blank_lines_are_skipped_and_counted(tmp_path):
    lines = ["# rig 3, 2026-05-01", "# operator: B. Hahn", "", "t,P,x", "0,200.5,1.25", "",
             "# valve re-opened", "0.1,250,2.5", "  # indented", "0.2,300.25,3.75", ""]
    table = read_table(_write(tmp_path / "rig.csv", "\n".join(lines)), **KPA_MM)
    _assert_rows(table)
    expected = [i + 1 for i, line in enumerate(lines) if line[:1].isdigit()]
    assert table.lines.tolist() == expected == [5, 8, 10]
    assert table.where(1) == f"file {tmp_path / 'rig.csv'}, line 8"
    # another prefix: '%' lines are comments, and '#' lines then are not
    percent = "\n".join(line.replace("#", "%") for line in lines)
    _assert_rows(read_table(_write(tmp_path / "pct.csv", percent), comment="%", **KPA_MM))


def test_a_header_written_as_a_comment_is_used(tmp_path):
    path = tmp_path / "savetxt.csv"
    np.savetxt(path, np.array(ROWS), delimiter=",", header="t,P,x")   # writes "# t,P,x"
    assert path.read_text().startswith("# t,P,x\n")
    table = read_table(path, **KPA_MM)
    _assert_rows(table)
    assert table.lines.tolist() == [2, 3, 4]


def test_skiprows_skips_a_preamble_of_any_form(tmp_path):
    preamble = ["Measurement export", "Rig: 3", "Date: 2026-05-01"]
    path = _write(tmp_path / "export.csv", "\n".join(preamble) + "\nt,P,x\n" + _rows(","))
    table = read_table(path, skiprows=3, **KPA_MM)
    _assert_rows(table)
    assert table.lines.tolist() == [5, 6, 7]
    # without it, the error says which skiprows makes the lines split alike
    with pytest.raises(ValueError, match=r"export.csv, line 4: 3 values for 1 columns .* the "
                                         r"lines from line 4 on split alike: a preamble above "
                                         r"the header\? pass skiprows=3"):
        read_table(path, **KPA_MM)


def test_a_missing_column_lists_the_files_header(tmp_path):
    text = "# rig 3\nZeit [s];p (kPa) µ;Weg [mm]\n0;200;1\n1;250;2\n"
    path = _write(tmp_path / "rig.csv", text, "cp1252")
    message = (r"missing column 'P' \(pressure\) in the file .*rig.csv; its header \(line 2\) "
               r"has 'Zeit \[s\]', 'p \(kPa\) µ', 'Weg \[mm\]': name the column with "
               r"columns=\{'P': 'p \(kPa\) µ'\}")
    with pytest.raises(ValueError, match=message):
        read_table(path, columns={"t": "Zeit [s]", "x": "Weg [mm]"}, **KPA_MM)
    with pytest.raises(ValueError, match=r"missing column 't' \(time\) .* columns=\{'t': '<a "
                                         r"column of the header>'\}"):
        read_table(path, **KPA_MM)


def test_a_bad_cell_names_the_files_line(tmp_path):
    lines = ["# rig 3", "", "t;P;x", "0;200,5;1,25", "# pause", "0,1;250;2,5", "",
             "0,2;abc;3,75"]
    path = _write(tmp_path / "rig.csv", "\n".join(lines) + "\n")
    line = next(i + 1 for i, text in enumerate(lines) if "abc" in text)       # counted here
    assert line == 8
    with pytest.raises(ValueError, match=rf"file .*rig.csv, line {line}, column 'P': not a "
                                         r"number: 'abc'$"):
        read_table(path, **KPA_MM)
    # a row with too few cells, and time going back, by their lines too
    lines[-1] = "0,2;300"
    with pytest.raises(ValueError, match=rf"rig.csv, line {line}: 2 values for 3 columns "
                                         r"\(header on line 3, separator ';'\)"):
        read_table(_write(path, "\n".join(lines)), **KPA_MM)
    lines[-1] = "0,05;300;3"
    with pytest.raises(ValueError, match=rf"time column 't' must be strictly increasing: line "
                                         rf"{line} \(0.05 s\) is not after line 6"):
        read_table(_write(path, "\n".join(lines)), **KPA_MM)
    lines[-1] = "0,2;nan;3"
    with pytest.raises(ValueError, match=rf"line {line}, column 'P': not a finite number: 'nan'"):
        read_table(_write(path, "\n".join(lines)), **KPA_MM)


def test_an_undetectable_separator_is_said_when_parsing_fails(tmp_path):
    path = _write(tmp_path / "ragged.csv", "t,P,x\n0;200;1\n0.1,250,2\n")
    with pytest.raises(ValueError, match=r"line 2: 1 values for 3 columns .*the separator could "
                                         r"not be detected .* a comma was assumed: pass sep="):
        read_table(path)
    # one column: nothing to detect, and nothing fails
    one = read_table(_write(tmp_path / "force.csv", "F\n10.5\n20\n"), required=("F",))
    assert one["F"].tolist() == [10.5, 20.0]


def test_tables_keep_row_numbers_and_ignore_the_file_options():
    table = read_table(pd.DataFrame(GOOD), sep=";", decimal=",", comment="%", skiprows=3)
    assert isinstance(table, Measurements)
    assert table.source == "DataFrame"
    assert table.lines.tolist() == [0, 1, 2, 3]
    assert table.where(2) == "DataFrame, row 2"
    assert (table.sep, table.decimal, table.encoding, table.P_offset) == (None, None, None, 0.0)
    assert read_measurements(GOOD)["P"].tolist() == GOOD["P"]


def test_read_options_are_read_tables_keywords():
    parameters = inspect.signature(read_table).parameters
    assert set(READ_OPTIONS) <= set(parameters)
    assert all(parameters[name].default is None for name in READ_OPTIONS)
    assert set(READ_OPTIONS) <= set(inspect.signature(read_measurements).parameters)


# -- pressure offset -------------------------------------------------------------------------

#: A static test in kPa whose sensor reads -1.3 kPa at 0 bar (the first five rows).
OFFSET_KPA = [-1.2, -1.3, -1.4, -1.3, -1.3, 150.0, 200.0, 250.0]


def _offset_file(tmp_path, P_kpa=OFFSET_KPA):
    lines = ["P;x;F"] + [f"{p:g};{i};{10 * i}".replace(".", ",") for i, p in enumerate(P_kpa)]
    return _write(tmp_path / "offset.csv", "\n".join(lines) + "\n"), lines


def test_a_small_negative_gauge_pressure_is_accepted_with_a_warning(tmp_path):
    path, lines = _offset_file(tmp_path)
    lowest = f"{min(OFFSET_KPA):g}".replace(".", ",")                 # "-1,4", as written
    line = next(i + 1 for i, text in enumerate(lines) if text.startswith(lowest + ";"))
    count = sum(p < 0 for p in OFFSET_KPA)
    with pytest.warns(UserWarning, match=rf"reads below 0 gauge at {count} points, the lowest "
                                         rf"-1400 Pa \(line {line}\): accepted as the sensor's "
                                         r"offset \(within 5 kPa of zero\); P_offset='auto'"):
        table = read_table(path, required=("P", "x", "F"), units={"P": "kPa", "x": "mm"})
    assert table.P_offset == 0.0
    assert table["P"].tolist() == [p * 1e3 for p in OFFSET_KPA]
    # a mapping too, by row
    with pytest.warns(UserWarning, match=r"the lowest -1 Pa \(row 1\)"):
        read_measurements({**GOOD, "P": [2e5, -1.0, 3e5, 3e5]})


def test_p_offset_auto_removes_the_offset_read_at_0_bar(tmp_path):
    path, _ = _offset_file(tmp_path)
    kw = {"required": ("P", "x", "F"), "units": {"P": "kPa", "x": "mm"}}
    table = read_table(path, P_offset="auto", **kw)
    raw = np.array(OFFSET_KPA) * 1e3
    offset = np.median(raw[np.abs(raw) <= NEGATIVE_GAUGE_TOLERANCE])      # the five 0-bar rows
    assert offset == -1300.0
    assert table.P_offset == offset
    assert table["P"].tolist() == (raw - offset).tolist()
    # a known offset [Pa, after conversion] is subtracted as given, without a warning
    known = read_table(path, P_offset=-1250.0, **kw)
    assert known.P_offset == -1250.0
    assert known["P"].tolist() == (raw + 1250.0).tolist()
    # no reading near 0 bar: "auto" subtracts nothing
    high = read_measurements({"P": [150e3, 200e3], "x": [0.0, 0.01], "F": [50.0, 20.0]},
                             required=("P", "x", "F"), P_offset="auto")
    assert high["P"].tolist() == [150e3, 200e3]
    with pytest.raises(ValueError, match="P_offset must be None, 'auto' or the sensor's reading"):
        read_table(path, P_offset="zero", **kw)


def test_a_pressure_below_the_tolerance_is_rejected_naming_the_line(tmp_path):
    P_kpa = [0.5, 150.0, -6.2, 250.0]
    path, lines = _offset_file(tmp_path, P_kpa)
    line = next(i + 1 for i, text in enumerate(lines) if text.startswith("-6,2"))
    with pytest.raises(ValueError, match=rf"offset.csv: pressure column 'P' must lie within 0-1 "
                                         rf"MPa \(gauge; down to -5 kPa .*; line {line} is "
                                         r"-6200 Pa$"):
        read_table(path, required=("P", "x", "F"), units={"P": "kPa", "x": "mm"})
    # the offset is subtracted before the check: the same reading passes with its offset
    table = read_table(path, required=("P", "x", "F"), units={"P": "kPa", "x": "mm"},
                       P_offset=-2e3)
    assert table["P"][2] == pytest.approx(-4.2e3, rel=1e-12)


# -- unit sanity -----------------------------------------------------------------------------

@pytest.mark.parametrize(("change", "units", "message"), [
    ({"x": [1.0, 2.0, 3.0, 4.0]}, {}, r"contraction column 'x' is declared in m: the largest "
     r"absolute contraction is 4 m, .*expected 1e-05-0.5 m\); it looks like mm: pass "
     r"units=\{'x': 'mm'\}"),
    ({"x": [1e-3, 2e-3, 3e-3, 4e-3]}, {"x": "um"}, r"largest absolute contraction is 4e-09 m"
     r".* it looks like m: pass units=\{'x': 'm'\}"),
    ({"F": [0.05, 0.1, 0.2, 0.3]}, {}, r"force column 'F' is declared in N: the largest absolute "
     r"force is 0.3 N.* it looks like kN: pass units=\{'F': 'kN'\}"),
    ({"F": [50.0, 100.0, 200.0, 300.0]}, {"F": "kN"}, r"largest absolute force is 300000 N.* "
     r"it looks like N: pass units=\{'F': 'N'\}"),
    ({"t": [0.0, 20.0, 40.0, 60.0]}, {}, r"time column 't' is declared in s: the median time "
     r"step is 20 s.* it looks like ms: pass units=\{'t': 'ms'\}"),
    ({"P": [0.2, 0.25, 0.3, 0.4]}, {"P": "kPa"}, r"declared in kPa but never exceeds 400 Pa; it "
     r"looks like MPa: pass units=\{'P': 'MPa'\}"),
])
def test_implausible_magnitudes_warn_and_name_the_plausible_unit(change, units, message):
    data = {**GOOD, "F": [100.0, 80.0, 60.0, 40.0], **change}
    with pytest.warns(UserWarning, match=message):
        read_measurements(data, required=("t", "P", "x", "F"), units=units)
    # the same values declared in the unit the warning names read without a warning
    (quantity, unit), = re.search(r"units=\{'(\w)': '(\w+)'\}", message.replace("\\", "")
                                  ).groups(),
    fixed = read_measurements(data, required=("t", "P", "x", "F"), units={quantity: unit})
    assert np.all(np.isfinite(fixed[quantity]))


def test_a_pressure_in_the_wrong_unit_above_1_mpa_says_which_unit():
    with pytest.raises(ValueError, match=r"row 0 is 2e\+08 Pa; recorded in Pa\? pass "
                                         r"units=\{'P': 'Pa'\}"):
        read_measurements(GOOD, units={"P": "kPa"})
