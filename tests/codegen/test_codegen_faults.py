"""The generated controller under faults: every case the code must refuse, hold or latch.

Each case below was a NaN or an out-of-range pressure with status OK before the code
checked its inputs, states and parameters (see pmctl.blocks.safety).
"""

import math

import numpy as np
import pytest
from codegen_support import compiler  # noqa: F401 - fixture

from pmctl import closed_loop, controller_blocks, ndo, pbc_controller, simulate_sampled
from pmctl.blocks.safety import CAUSES as NAMED_CAUSES
from pmctl.blocks.safety import SAFETY_BOUNDS, safety_limits
from pmctl.blocks.safety import STATUS as NAMED_STATUS
from pmctl.codegen import CAUSES, STATUS, build, generate_c
from pmctl.sim.sampled import faulty_sensor, position_sensor

TS = 0.01
START = (0.02, 0.0, 0.02, 0.0, 0.0)
OK, HELD, FAULT, BAD_PARAMS = 0, 1, 2, 3
FLT_MAX = float(np.finfo(np.float32).max)


def _compiled(tmp_path, law="pbcndo", real="double", **kwargs):
    controller, observer = controller_blocks(law)
    return build(generate_c(controller, observer, Ts=TS, real=real,
                            out_dir=tmp_path / f"{law}_{real}", **kwargs))


def test_status_and_cause_codes_are_defined_in_the_header(tmp_path, compiler):  # noqa: F811
    header = _compiled(tmp_path).code.header.read_text()
    for table, prefix in ((NAMED_STATUS, "PMCTL_CTRL_"), (NAMED_CAUSES, "PMCTL_CTRL_CAUSE_")):
        for code, (name, _) in table.items():
            define = f"#define {prefix}{name} "
            line = next(li for li in header.splitlines() if li.startswith(define))
            assert line.split()[2] == str(code)
    assert STATUS[FAULT] == NAMED_STATUS[FAULT][1]
    assert CAUSES[9] == NAMED_CAUSES[9][1]


def test_a_nan_start_latches_a_fault_with_the_safe_pressure(tmp_path, compiler):  # noqa: F811
    c = _compiled(tmp_path, safety={"P_safe": 1e5})
    assert c.init(math.nan, 0.0, 0.02, 0.0) == FAULT
    assert c.state["cause"] == 9                                   # BAD_START
    for _ in range(3):                                             # latched
        assert c.step(*START) == (FAULT, 1e5, 0.0)
    assert c.reset(*START) == OK                                   # until reset
    assert c.step(*START).status == OK


@pytest.mark.parametrize("real", ["double", "float"])
def test_one_huge_reference_sample_is_held_and_the_loop_goes_on(real, tmp_path,
                                                                 compiler):  # noqa: F811
    c = _compiled(tmp_path, real=real)
    c.init(*START)
    good = c.step(*START)
    bad = c.step(0.02, 0.0, FLT_MAX, 0.0, 0.0)
    assert (bad.status, bad.P, bad.d_hat) == (HELD, good.P, good.d_hat)
    assert c.state["cause"] == 5                                   # REFERENCE
    later = [c.step(*START) for _ in range(5)]
    assert all(r.status == OK and math.isfinite(r.P) and 0.0 <= r.P <= 600e3 for r in later)


@pytest.mark.parametrize(("key", "value"), [
    ("Ts", math.nan), ("Ts", -0.01), ("Ts", 0.0), ("pbc.eta_gain", math.nan),
    ("ndo.c2", math.nan), ("ndo.M", 0.0), ("ndo.v_blend", 0.0), ("pbc.M", -3.0),
    ("pbc.P_max", -1.0), ("safety.held_max", 2.5), ("safety.P_safe", 7e5),
    ("safety.x_min", 1.0)])
def test_a_parameter_out_of_its_range_is_refused_by_init_and_step(key, value, tmp_path,
                                                                   compiler):  # noqa: F811
    c = _compiled(tmp_path)
    c.set_params({key: value})
    assert c.init(*START) == BAD_PARAMS
    result = c.step(*START)
    assert result.status == BAD_PARAMS
    assert math.isfinite(result.P)
    assert result.d_hat == 0.0
    # the pressure limits themselves are invalid only for P_max = -1: then 0 Pa
    assert result.P == 0.0
    c.set_params({key: c.code.params[key]})                       # fixed: init again
    assert c.init(*START) == OK


def test_c_init_refuses_exactly_what_the_python_blocks_refuse(tmp_path, compiler):  # noqa: F811
    """Each parameter in turn NaN, inf, 0, -1, huge: the C init and the Python checks agree."""
    c = _compiled(tmp_path)
    pbc, observer = controller_blocks("pbcndo")
    for key, default in c.code.params.items():
        for value in (math.nan, math.inf, 0.0, -1.0, 1e30, 0.5 * default, 2.0 * default):
            c.set_params(dict(c.code.params))
            c.set_params({key: value})
            merged = {**pbc.params, **observer.params, key: value}
            try:
                if key == "Ts" and not (math.isfinite(value) and value > 0):
                    raise ValueError(key)
                for block in (pbc, observer):
                    block.pmctl_block.validate(merged)
                limits = {k.partition(".")[2]: (value if k == key else v)
                          for k, v in c.code.params.items() if k.startswith("safety.")}
                safety_limits(TS, merged["pbc.P_min"], merged["pbc.P_max"], **limits)
                python_ok = True
            except ValueError:
                python_ok = False
            assert (c.init(*START) != BAD_PARAMS) == python_ok, (key, value)
    assert set(SAFETY_BOUNDS) <= {k.partition(".")[2] for k in c.code.params}


def test_held_max_rejections_in_a_row_latch_a_fault(tmp_path, compiler):  # noqa: F811
    c = _compiled(tmp_path, safety={"held_max": 4, "P_safe": 2e5})
    c.init(*START)
    good = c.step(*START)
    statuses = [c.step(math.nan, 0.0, 0.02, 0.0).status for _ in range(4)]
    assert statuses == [HELD, HELD, HELD, FAULT]
    assert c.state["cause"] == 8                                   # HELD_TOO_LONG
    assert c.step(*START) == (FAULT, 2e5, 0.0)                     # latched
    assert good.status == OK


@pytest.mark.parametrize(("field", "value", "cause"), [
    (0, 0.6, 2), (1, 0.6, 3), (0, 0.02 + 0.006, 4), (3, 0.6, 5), (4, 200.0, 5)])
def test_each_implausible_input_is_named(field, value, cause, tmp_path,
                                         compiler):  # noqa: F811
    # defaults: x in [-0.1, 0.5] m, |v| <= 0.5 m/s, dx_max = v_max Ts = 5 mm, |a_ref| <= 100
    c = _compiled(tmp_path)
    c.init(*START)
    sample = list(START)
    sample[field] = value
    assert c.step(*sample).status == HELD
    assert c.state["cause"] == cause


def test_a_jump_is_allowed_to_grow_with_the_samples_held(tmp_path, compiler):  # noqa: F811
    # after n rejected samples the bound is dx_max (n + 1): a real move during a drop-out
    c = _compiled(tmp_path)
    c.init(*START)
    assert c.step(math.nan, 0.0, 0.02, 0.0).status == HELD
    assert c.step(0.029, 0.0, 0.02, 0.0).status == OK             # 9 mm <= 2 x 5 mm


@pytest.mark.parametrize("discretisation", ["euler", "zoh"])
@pytest.mark.parametrize("fault", [
    {"dx": 0.01}, {"dv": 1.0}, {"value": math.nan}, {"value": math.nan, "count": 5},
    {"value": math.nan, "count": 12}, {"value": math.inf}])
def test_python_mirror_and_compiled_code_agree_on_a_fault(fault, discretisation, tmp_path,
                                                           compiler):  # noqa: F811
    """simulate_sampled(safety=True) and the compiled code: same pressures, statuses, causes."""
    loop = closed_loop(pbc_controller(), observer=ndo(discretisation=discretisation))
    python, P = _mirror_and_code(loop, 0.005, 2.0, 200, fault, tmp_path)
    assert np.all(np.isfinite(P))
    assert np.all((P >= 0.0) & (P <= 600e3))
    expected = {"dx": HELD, "dv": HELD, "value": HELD}[next(iter(fault))]
    count = fault.get("count", 1)
    if count >= 10:                      # held_max = 10 rejections in a row: a fault
        assert python.controller_status[200 + 9] == FAULT
        assert np.all(python.controller_status[209:] == FAULT)
    else:
        assert np.all(python.controller_status[200:200 + count] == expected)
        assert np.all(python.controller_status[200 + count:] == OK)


@pytest.mark.parametrize("fault", [{"dx": 0.01}, {"value": math.nan, "count": 3},
                                   {"value": math.nan, "count": 11}])
def test_the_pid_mirror_agrees_with_its_compiled_code_on_a_fault(fault, tmp_path,
                                                                 compiler):  # noqa: F811
    # at 2 ms: the PID loop is stable up to 5.6 ms
    python, _ = _mirror_and_code(closed_loop("pid"), 0.002, 1.0, 300, fault, tmp_path)
    assert (FAULT in python.controller_status) == (fault.get("count", 1) >= 10)


def _mirror_and_code(loop, Ts, T, at, fault, tmp_path):
    """The Python mirror's run with the fault at sample ``at``, checked equal to the C code's.

    Returns the mirror's response and its pressure [Pa].
    """
    compiled = build(generate_c(loop, Ts=Ts, out_dir=tmp_path))
    sensor = faulty_sensor(position_sensor(), at=at, **fault)
    python = simulate_sampled(loop, T=T, Ts=Ts, sensor=sensor, safety=True)
    sil = simulate_sampled(loop, T=T, Ts=Ts, sensor=sensor, digital=compiled)
    P = [r.outputs[r.output_labels.index("P")] for r in (python, sil)]
    assert np.array_equal(P[0], P[1])
    assert np.array_equal(python.controller_status, sil.controller_status)
    assert np.array_equal(python.controller_cause, sil.controller_cause)
    return python, P[0]
