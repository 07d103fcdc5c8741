"""Measurements in: units, column names, and errors that name the column and the first bad row."""

import numpy as np
import pandas as pd
import pytest

from pmctl.identify import read_measurements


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
    ({"P": [2e5, -1.0, 3e5, 3e5]}, r"pressure column 'P' must lie within .* row 1"),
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
