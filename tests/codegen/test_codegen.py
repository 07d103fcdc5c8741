"""Generated C code: compiles warning-free, holds the blocks' parameters, steps as the blocks do.

The Python blocks are the specification here: pmctl.sim.sampled evaluates the observer's
output, the law, then one forward-Euler step of the observer (or PID) states, and the C
step must give the same numbers. The laws themselves are checked against closed forms
in test_blocks.py.
"""

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
from codegen_support import compiler, require  # noqa: F401 - fixture

from pmctl import (
    TABLE1,
    closed_loop,
    controller_blocks,
    friction,
    ndo,
    pbc_controller,
    pid_controller,
    pressure_valve,
    rest_state,
    spring_breakpoint,
)
from pmctl.blocks._block import hold_factors
from pmctl.blocks.safety import safety_limits
from pmctl.codegen import CAUSES, STATUS, CompilerError, GeneratedCode, build, generate_c
from pmctl.codegen.compiler import CORTEX_M4F_FLAGS, FLAGS, compile_c

TS = 0.01
#: A one-range spring law (Km = Kn): Table 1's C with the Km line everywhere.
ONE_RANGE = {**TABLE1["C"], "Kn0": TABLE1["C"]["Km0"], "Kn1": TABLE1["C"]["Km1"]}

VARIANTS = {
    "pbcndo": lambda: controller_blocks("pbcndo", "C2", M=3.0),
    "pbc": lambda: (pbc_controller("C1"), None),
    "pbc_inflation": lambda: (pbc_controller(damping="inflation", eta_gain=500.0), None),
    "pbcndo_deflation": lambda: (pbc_controller(damping="deflation"), ndo(damping="deflation")),
    "pbcndo_one_range": lambda: (pbc_controller(ONE_RANGE), ndo(ONE_RANGE)),
    "pid": lambda: (pid_controller(), None),
    "pid_filtered": lambda: (pid_controller(derivative="filtered"), None),
    "pid_no_feedforward": lambda: (pid_controller(feedforward=False, ki=0.0), None),
}
#: More checks than the build's own flags: no float silently widened to double, no
#: narrowing, no shadowed names, every public function declared.
STRICT = ("-Wdouble-promotion", "-Wconversion", "-Wshadow", "-Wstrict-prototypes",
          "-Wmissing-prototypes")


def _generate(name, tmp_path, real="double", **kwargs):
    controller, observer = VARIANTS[name]()
    # these tests check the code against the blocks, not the loop's stability at TS
    kwargs.setdefault("check_stability", False)
    return generate_c(controller, observer, Ts=TS, real=real, out_dir=tmp_path / name, **kwargs)


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", list(VARIANTS))
def test_generated_code_compiles_warning_free(name, real, tmp_path, compiler):  # noqa: F811
    code = _generate(name, tmp_path, real)
    for opt in ("-O0", "-O2"):
        command = [compiler, *FLAGS, *STRICT, opt, "-c", str(code.source),
                   "-o", str(tmp_path / f"{name}{opt}.o")]
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        assert result.returncode == 0, result.stderr
        assert result.stderr == ""


@pytest.mark.parametrize("real", ["double", "float"])
def test_code_uses_only_math_h_no_globals_no_heap(real, tmp_path, compiler):  # noqa: F811
    code = _generate("pbcndo", tmp_path, real)
    for path in (code.header, code.source):
        includes = re.findall(r"#include\s+(\S+)", path.read_text())
        assert set(includes) <= {"<math.h>", f'"{code.prefix}.h"'}
    require(shutil.which("nm") is not None, "nm (binutils) was not found")
    obj = compile_c([code.source], tmp_path / "ctrl.o", cc=compiler, shared=False,
                    include=[code.directory])
    symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True,
                             check=True).stdout.split("\n")
    kinds = {line.split()[-1]: line.split()[-2] for line in symbols if line.strip()}
    # functions (T, t), read-only literals (r) and the math library only: no data, no bss
    assert set(kinds.values()) <= {"T", "t", "r", "U"}
    assert {name for name, kind in kinds.items() if kind == "U"} <= {"tanh", "tanhf", "expm1",
                                                                     "expm1f"}
    public = sorted(name for name, kind in kinds.items() if kind == "T")
    assert public == [f"{code.prefix}_{f}" for f in ("default_params", "init", "reset", "step")]



def test_fast_math_is_refused_at_compile_time(tmp_path, compiler):  # noqa: F811
    # -ffast-math would drop the isfinite() tests, and a NaN sample would reach the valve
    code = _generate("pbcndo", tmp_path)
    with pytest.raises(CompilerError, match="without -ffast-math"):
        compile_c([code.source], tmp_path / "fast.o", cc=compiler, shared=False,
                  include=[code.directory], extra=["-ffast-math"])


#: Steps of a C++ program that uses the generated controller: the start and two samples.
CPP_MAIN = """\
#include <cstdio>
#include "{prefix}.h"

int main()
{{
    {prefix}_params params;
    {prefix}_state state;
    {prefix}_outputs out;
    {prefix}_default_params(&params);
    const {prefix}_inputs start = {{0.023, 0.0, 0.023, 0.0, 0.0}};
    {prefix}_init(&state, &params, &start);
    const {prefix}_inputs samples[2] = {{{{0.024, 0.001, 0.0235, 0.002, 0.0}},
                                        {{0.0245, 0.002, 0.0238, 0.003, -0.001}}}};
    for (int k = 0; k < 2; ++k) {{
        const int status = {prefix}_step(&state, &params, &samples[k], &out);
        std::printf("%d %.17g %.17g\\n", status, (double)out.P, (double)out.d_hat);
    }}
    return 0;
}}
"""


@pytest.mark.parametrize("real", ["double", "float"])
def test_cpp_firmware_includes_the_header_and_links_the_c_object(real, tmp_path,
                                                                 compiler):  # noqa: F811
    cxx = shutil.which("g++") or shutil.which("clang++")
    require(cxx is not None, "no C++ compiler (g++ or clang++) was found")
    code = _generate("pbcndo", tmp_path, real)
    obj = compile_c([code.source], tmp_path / "ctrl.o", cc=compiler, shared=False,
                    include=[code.directory])
    main = tmp_path / "main.cpp"
    main.write_text(CPP_MAIN.format(prefix=code.prefix))
    program = tmp_path / "firmware"
    result = subprocess.run([cxx, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic",
                             f"-I{code.directory}", str(main), str(obj), "-lm", "-o",
                             str(program)], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    lines = subprocess.run([str(program)], capture_output=True, text=True,
                           check=True).stdout.split("\n")
    # the same steps through the shared library Python loads: the same numbers, bit for bit
    compiled = build(code)
    compiled.init(0.023, 0.0, 0.023, 0.0, 0.0)
    for line, sample in zip(lines, [(0.024, 0.001, 0.0235, 0.002, 0.0),
                                    (0.0245, 0.002, 0.0238, 0.003, -0.001)], strict=False):
        status, P, d_hat = line.split()
        step = compiled.step(*sample)
        assert (int(status), float(P), float(d_hat)) == (step.status, step.P, step.d_hat)
    assert len([line for line in lines if line]) == 2


def _arm(tool):
    path = shutil.which(f"arm-none-eabi-{tool}")
    require(path is not None, f"arm-none-eabi-{tool} was not found (Debian: gcc-arm-none-eabi)")
    return path


@pytest.mark.parametrize("name", ["pbcndo", "pbc", "pid", "pid_filtered", "pbcndo_one_range"])
def test_float_code_builds_for_cortex_m4f_in_single_precision(name, tmp_path):
    code = _generate(name, tmp_path, "float")
    obj = tmp_path / f"{name}.o"
    result = subprocess.run([_arm("gcc"), *FLAGS, *CORTEX_M4F_FLAGS, "-O2", "-fstack-usage",
                             "-c", str(code.source), "-o", str(obj)], capture_output=True,
                            text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    symbols = subprocess.run([_arm("nm"), str(obj)], capture_output=True, text=True,
                             check=True).stdout.split("\n")
    undefined = {line.split()[-1] for line in symbols if line.split()[:1] == ["U"]}
    # no run-time helper of soft double arithmetic (__aeabi_dadd, ...): every operation is
    # single precision on the FPU; tanhf and expm1f are the only library functions
    assert undefined <= {"tanhf", "expm1f"}
    _text, data, bss = subprocess.run([_arm("size"), str(obj)], capture_output=True, text=True,
                                      check=True).stdout.splitlines()[1].split()[:3]
    assert (int(data), int(bss)) == (0, 0)                    # no globals
    usage = obj.with_suffix(".su").read_text().splitlines()    # "file:line:col:name bytes kind"
    step = [line.split() for line in usage if line.split()[0].endswith(f"{code.prefix}_step")]
    assert len(step) == 1
    assert step[0][2] == "static"                              # bounded, known when compiled
    assert int(step[0][1]) < 256

def test_float_code_has_float_literals_and_functions_only(tmp_path):
    for name in VARIANTS:
        text = _generate(name, tmp_path, "float").source.read_text()
        code_only = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        literals = re.findall(r"(?<![\w.])\d+\.\d*(?:e[+-]?\d+)?f?|\d+e[+-]?\d+f?", code_only)
        assert literals
        assert all(lit.endswith("f") for lit in literals), literals
        assert "tanh(" not in code_only
        assert "HUGE_VAL;" not in code_only
        assert "typedef float" in _generate(name, tmp_path, "float").header.read_text()
        assert "params->Ts = 0.01f;" in text      # the shortest literal of the float value


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", ["pbcndo", "pid_filtered", "pbcndo_one_range"])
def test_default_params_are_the_block_parameters(name, real, tmp_path, compiler):  # noqa: F811
    controller, observer = VARIANTS[name]()
    compiled = build(_generate(name, tmp_path, real))
    limits = safety_limits(TS, controller.params[f"{controller.name}.P_min"],
                           controller.params[f"{controller.name}.P_max"])
    expected = {"Ts": TS, **controller.params, **(observer.params if observer else {}),
                **{f"safety.{k}": v for k, v in limits.items()}}
    cast = float if real == "double" else (lambda v: float(np.float32(v)))
    assert compiled.params == {k: cast(v) for k, v in expected.items()}


def test_parameter_overrides_reach_the_code(tmp_path):
    code = _generate("pbcndo", tmp_path, params={"pbc.eta_gain": 500.0, "ndo.c2": 300.0})
    assert code.params["pbc.eta_gain"] == 500.0
    assert code.params["ndo.c2"] == 300.0
    assert "params->pbc.eta_gain = 500.0;" in code.source.read_text()
    assert GeneratedCode.load(code.directory) == code


def _inputs(rng, n, x=(0.004, 0.045)):
    """Random measurements and references [m, m/s, m, m/s, m/s^2] on both spring branches."""
    return np.column_stack([rng.uniform(*x, n), rng.uniform(-0.08, 0.08, n),
                            rng.uniform(0.008, 0.038, n), rng.uniform(-0.03, 0.03, n),
                            rng.uniform(-0.05, 0.05, n)])


@pytest.mark.parametrize("name", ["pbcndo", "pbcndo_deflation", "pbcndo_one_range"])
def test_pbcndo_step_is_the_python_sample(name, tmp_path, compiler):  # noqa: F811
    pbc, observer = VARIANTS[name]()
    compiled = build(_generate(name, tmp_path))
    rng = np.random.default_rng(1)
    pressures = []
    info = observer.pmctl_block
    phi = hold_factors(info, info.local(observer.params), TS)
    # zero-order hold: phi = (1 - exp(-c2 Ts / M)) / (c2 Ts / M); forward Euler: phi = 1
    c2_ts_m = TS * observer.params["ndo.c2"] / observer.params["ndo.M"]
    assert (phi or [1.0])[0] == pytest.approx(
        -math.expm1(-c2_ts_m) / c2_ts_m if info.options["discretisation"] == "zoh" else 1.0,
        rel=1e-15)
    for x, v, x_ref, v_ref, a_ref in _inputs(rng, 300):
        z = rng.uniform(-40.0, 40.0)
        compiled.set_state({"ndo.z": z, "P": 1.0, "x_last": x})
        result = compiled.step(x, v, x_ref, v_ref, a_ref)
        d_hat = observer.output(0.0, [z], [x, v, x_ref, v_ref, a_ref, 0.0])[0]
        P = pbc.output(0.0, [], [x, v, x_ref, v_ref, a_ref, d_hat])[0]
        rate = observer.updfcn(0.0, [z], [x, v, x_ref, v_ref, a_ref, P], observer.params)[0]
        z_next = z + (TS if phi is None else TS * phi[0]) * rate
        assert result == (0, P, d_hat)
        assert compiled.state == {"ndo.z": z_next, "P": P, "d_hat": d_hat, "x_last": x,
                                  "held": 0, "mode": 0, "cause": 0}
        pressures.append(P)
    # both branches of the spring law (and the limits) were exercised
    p_star = spring_breakpoint(pbc.pmctl_block.local(pbc.params))
    assert min(pressures) < min(p_star, 2e5)
    assert max(pressures) > 2.3e5


@pytest.mark.parametrize("name", ["pbc", "pbc_inflation"])
def test_pbc_step_is_the_python_block(name, tmp_path, compiler):  # noqa: F811
    pbc, _ = VARIANTS[name]()
    compiled = build(_generate(name, tmp_path))
    for x, v, x_ref, v_ref, a_ref in _inputs(np.random.default_rng(2), 200):
        compiled.set_state({"x_last": x})
        result = compiled.step(x, v, x_ref, v_ref, a_ref)
        assert result == (0, pbc.output(0.0, [], [x, v, x_ref, v_ref, a_ref, 0.0])[0], None)


@pytest.mark.parametrize("name", ["pid", "pid_filtered", "pid_no_feedforward"])
def test_pid_step_is_the_python_sample(name, tmp_path, compiler):  # noqa: F811
    pid, _ = VARIANTS[name]()
    compiled = build(_generate(name, tmp_path))
    labels = pid.state_labels
    rng = np.random.default_rng(3)
    clipped = 0
    for x, v, x_ref, v_ref, _ in _inputs(rng, 300):
        s = [rng.uniform(-2e-4, 2e-4), rng.uniform(-0.01, 0.01)][:len(labels)]
        compiled.set_state({**{f"pid.{k}": value for k, value in zip(labels, s, strict=True)},
                            "x_last": x})
        result = compiled.step(x, v, x_ref, v_ref, 0.0)
        P = pid.output(0.0, s, [x, v, x_ref, v_ref])[0]
        nxt = np.asarray(s) + TS * np.asarray(pid.updfcn(0.0, s, [x, v, x_ref, v_ref], pid.params))
        assert result == (0, P, None)
        assert [compiled.state[f"pid.{k}"] for k in labels] == nxt.tolist()
        clipped += P in (0.0, 600e3)
    assert 0 < clipped < 300       # the anti-windup was exercised, not only


def test_h1_not_positive_is_a_python_error_and_a_c_status(tmp_path, compiler):  # noqa: F811
    pbc, observer = VARIANTS["pbcndo"]()
    compiled = build(_generate("pbcndo", tmp_path, safety={"dx_max": 1.0}))
    compiled.init(0.02, 0.0, 0.02, 0.0, 0.0)
    good = compiled.step(0.02, 0.0, 0.02, 0.0, 0.0)
    before = compiled.state
    # far beyond the contraction where F1 - B1 v - Kn1 x changes sign (about 84 mm for C2)
    bad_in = [0.1, 0.0, 0.02, 0.0, 0.0]
    z = compiled.state["ndo.z"]
    d_hat = observer.output(0.0, [z], [*bad_in, 0.0])[0]
    with pytest.raises(ValueError, match="H1 = F1 - B1 v - K1 x"):
        pbc.output(0.0, [], [*bad_in, d_hat])
    bad = compiled.step(*bad_in)
    assert bad.status == 1
    assert STATUS[1].startswith("sample rejected")
    assert CAUSES[compiled.state["cause"]].startswith("the law is undefined")
    assert (bad.P, bad.d_hat) == (good.P, good.d_hat)   # the last outputs are held ...
    # ... and the observer does not integrate the sample
    assert compiled.state == {**before, "held": 1, "cause": 6}


def test_pid_feedforward_h1_error_and_status(tmp_path, compiler):  # noqa: F811
    pid, _ = VARIANTS["pid"]()
    compiled = build(_generate("pid", tmp_path, safety={"dx_max": 1.0}))
    compiled.init(0.02, 0.0, 0.02, 0.0)
    good = compiled.step(0.02, 0.0, 0.02, 0.0)
    before = compiled.state
    with pytest.raises(ValueError, match="H1"):
        pid.output(0.0, [0.0], [0.1, 0.0, 0.1, 0.0])
    bad = compiled.step(0.1, 0.0, 0.1, 0.0)
    assert (bad.status, bad.P) == (1, good.P)
    assert compiled.state == {**before, "held": 1, "cause": 6}      # states kept


def test_non_finite_input_holds_and_bad_parameters_latch_the_safe_pressure(
        tmp_path, compiler):  # noqa: F811
    compiled = build(_generate("pbcndo", tmp_path, safety={"P_safe": 1e5}))
    assert compiled.init(0.02, 0.0, 0.02, 0.0, 0.0) == 0
    good = compiled.step(0.02, 0.0, 0.02, 0.0, 0.0)
    state = compiled.state
    for held, bad in enumerate((math.nan, math.inf), start=1):
        assert compiled.step(bad, 0.0, 0.02, 0.0, 0.0) == (1, good.P, good.d_hat)
        assert compiled.state == {**state, "held": held, "cause": 1}
    # two distinct parallel spring lines have no breakpoint: refused at the next step
    compiled.set_params({"pbc.Kn1": compiled.params["pbc.Km1"]})
    assert compiled.step(0.02, 0.0, 0.02, 0.0, 0.0) == (3, 1e5, 0.0)
    assert (compiled.state["mode"], compiled.state["cause"]) == (3, 10)
    assert compiled.init(0.02, 0.0, 0.02, 0.0, 0.0) == 3        # and by init


@pytest.mark.parametrize("controller", ["pbcndo", "pid_filtered"])
def test_init_is_the_rest_state(controller, tmp_path, compiler):  # noqa: F811
    blocks = VARIANTS[controller]()
    loop = closed_loop(blocks[0], observer=blocks[1])
    compiled = build(generate_c(loop, Ts=TS, out_dir=tmp_path, check_stability=False))
    x0 = rest_state(loop, overrides={"plant_x": 0.021, "plant_v": 0.004})
    x_ref, v_ref, a_ref = loop.syslist[0].output(0.0, [], [])
    compiled.init(0.021, 0.004, x_ref, v_ref, a_ref)
    state = compiled.state
    for key in compiled.code.states:
        assert state[key] == x0[loop.state_labels.index(key.replace(".", "_"))]
    assert state["P"] == 0.0           # P_safe = P_min until the first accepted sample
    compiled.step(0.0215, 0.004, x_ref, v_ref, a_ref)
    assert compiled.reset(0.021, 0.004, x_ref, v_ref, a_ref) == 0
    assert compiled.state == state


def test_a_loop_gives_its_controller_and_observer(tmp_path):
    loop = closed_loop("pbcndo", disturbance=friction(5.0))
    code = generate_c(loop, Ts=0.005, out_dir=tmp_path, prefix="rig")
    assert (code.law, code.blocks, code.states, code.Ts) == ("pbcndo", ("pbc", "ndo"),
                                                             ("ndo.z",), 0.005)
    assert {"rig.h", "rig.c", "rig.json"} <= {p.name for p in tmp_path.iterdir()}
    assert code.units["pbc.eta_gain"] == "N s/m"
    assert code.units["ndo.F1"] == "N/Pa"


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"real": "half"}, "real must be one of"),
    ({"prefix": "1ctrl"}, "prefix must be a C identifier"),
    ({"prefix": "double"}, "prefix must be a C identifier"),
    ({"Ts": 0.0}, "sample period Ts"),
    ({"Ts": math.nan}, "sample period Ts"),
    ({"params": {"pbc.eta_gain": -1.0}}, r"pbc.eta_gain .* must be >= 0"),
    ({"params": {"plant.M": 2.0}}, "unknown parameter 'plant.M'"),
])
def test_bad_arguments_are_errors_that_name_them(kwargs, match, tmp_path):
    pbc, observer = VARIANTS["pbcndo"]()
    with pytest.raises(ValueError, match=match):
        generate_c(pbc, observer, **{"Ts": TS, "out_dir": tmp_path, **kwargs})


@pytest.mark.parametrize(("args", "match"), [
    ((friction(),), "controller must be a pmctl block of law"),
    ((pid_controller(), ndo()), "observer of a pid_controller must be none"),
    ((pbc_controller(), pbc_controller(name="other")), "observer of a pbc_controller must be ndo"),
    ((pbc_controller(name="ctrl"), ndo(name="ctrl")), "need different names"),
    ((pbc_controller(name="my-pbc"),), "block name must be a C identifier"),
    ((closed_loop("pbcndo", valve=pressure_valve(0.03)),), "must read the pressure P"),
])
def test_unsupported_blocks_are_refused(args, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        generate_c(*args, Ts=TS, out_dir=tmp_path)


def test_build_reports_a_missing_compiler(tmp_path, monkeypatch):
    code = _generate("pbc", tmp_path)
    monkeypatch.setattr("pmctl.codegen.compiler.find_compiler", lambda: None)
    with pytest.raises(CompilerError, match="no C compiler found"):
        build(code)


def test_build_reports_compiler_errors(tmp_path, compiler):  # noqa: F811
    code = _generate("pbc", tmp_path)
    code.source.write_text(code.source.read_text() + "\nstatic int unused;\n")
    with pytest.raises(CompilerError, match="unused"):
        build(code)
