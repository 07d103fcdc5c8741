import math

import pytest

from pmctl import COEFFICIENT_KEYS, TABLE1, TABLE1_PRINTED, resolve_coefficients, spring_breakpoint


def test_presets_have_exactly_the_table_keys():
    assert set(TABLE1) == {"C", "C1", "C2"}
    for preset in TABLE1.values():
        assert tuple(preset) == COEFFICIENT_KEYS


def test_nominal_set_in_si_units():
    c = TABLE1["C"]
    assert c["F0"] == pytest.approx(-103.36)
    assert c["F1"] == pytest.approx(719.75e-6)
    assert c["Km0"] == pytest.approx(1.5010e4)
    assert c["Km1"] == pytest.approx(-5.703e-2)
    assert c["Kn0"] == pytest.approx(259.8)
    assert c["Kn1"] == pytest.approx(0.858e-2)
    assert c["B0i"] == pytest.approx(52.08)
    assert c["B1i"] == pytest.approx(-124.5e-6)
    assert c["B0d"] == pytest.approx(-3.19)
    assert c["B1d"] == pytest.approx(90.22e-6)
    # F1 in N/Pa: about 290 N of contractile gain at 400 kPa
    assert c["F1"] * 400e3 == pytest.approx(287.9, abs=0.1)


@pytest.mark.parametrize(("name", "factor"), [("C1", 0.9), ("C2", 1.1)])
def test_perturbed_sets_are_scaled_nominal(name, factor):
    for key in COEFFICIENT_KEYS:
        assert TABLE1[name][key] == pytest.approx(factor * TABLE1["C"][key], rel=1e-15)


def test_printed_table_matches_scaling_except_c2_b0d_misprint():
    mismatches = []
    for name in ("C1", "C2"):
        for key in COEFFICIENT_KEYS:
            printed, exact = TABLE1_PRINTED[name][key], TABLE1[name][key]
            if not math.isclose(printed, exact, rel_tol=2e-3):
                mismatches.append((name, key, printed, exact))
    assert [(n, k) for n, k, *_ in mismatches] == [("C2", "B0d")]
    assert mismatches[0][3] == pytest.approx(-3.509)


def test_tables_are_read_only():
    with pytest.raises(TypeError):
        TABLE1["C"]["F0"] = 0.0
    with pytest.raises(TypeError):
        TABLE1["C3"] = {}


@pytest.mark.parametrize("name", ["C", "C1", "C2"])
def test_spring_lines_meet_at_the_same_breakpoint(name):
    c = TABLE1[name]
    p_star = spring_breakpoint(c)
    assert p_star == pytest.approx(224.8e3, abs=50)
    k_low = c["Km0"] + c["Km1"] * p_star
    k_high = c["Kn0"] + c["Kn1"] * p_star
    assert k_low == pytest.approx(k_high, rel=1e-12)
    scale = {"C": 1.0, "C1": 0.9, "C2": 1.1}[name]
    assert k_low == pytest.approx(2189 * scale, rel=1e-3)


def test_resolve_returns_a_copy_of_a_mapping():
    custom = dict(TABLE1["C"], F0=-100.0)
    out = resolve_coefficients(custom)
    assert out == custom
    assert out is not custom


@pytest.mark.parametrize(
    ("coeffs", "message"),
    [
        ("C3", r"unknown coefficient preset 'C3'.*'C', 'C1', 'C2'"),
        ({k: v for k, v in TABLE1["C"].items() if k != "B1d"}, r"missing: B1d"),
        ({**TABLE1["C"], "F2": 1.0}, r"unexpected: F2"),
        ({**TABLE1["C"], "F1": float("nan")}, r"coefficient F1 must be finite"),
        ({**TABLE1["C"], "F1": "abc"}, r"coefficient F1 must be a finite number"),
        ({**TABLE1["C"], "Kn1": TABLE1["C"]["Km1"]}, r"Km1 and Kn1 must differ"),
        (42, r"preset name .* or a mapping"),
    ],
)
def test_bad_coefficients_are_rejected(coeffs, message):
    with pytest.raises(ValueError, match=message):
        resolve_coefficients(coeffs)
