"""numpydoc validation of every public docstring.

A parameter missing from a docstring (PR01) or documented but not in the signature (PR02)
fails here, as does any other check of the docstring's layout, summary, parameters and
returns that numpydoc makes, less the few exclusions below. Public means listed in
``pmctl.__all__`` or in the ``__all__`` of a public submodule, found as the API reference
finds them, so a new module is covered as soon as it exists.
"""

import importlib
import pkgutil

import pytest
from numpydoc.validate import ERROR_MSGS, validate

import pmctl

# Every check of the families GL (layout), SS (summary), PR (parameters), RT (returns) and
# YD (yields), less these. Extended summaries, See Also sections and examples (ES, SA, EX)
# are welcome where they help but not required of every function.
EXCLUDED = {
    "SS05",  # summaries say what a factory returns ("Static block e = x - x_ref."): the
             # project's style, for which ruff's D401 is switched off too
    "PR04",  # a group documented by reference ("rule, v_blend / Damping rule, see ...")
             # takes its types from the place it refers to
    "RT02",  # "K0, K1 : float or array": two returned values named on one line
    "RT04",  # a returned value may start with its symbol ("d = -(Fc tanh(v / v_s) + Fv v).")
}
CHECKS = {code for code in ERROR_MSGS if code[:2] in {"GL", "SS", "PR", "RT", "YD"}} - EXCLUDED

# Docstrings known to fail, in modules under work in another change; each is expected to fail
# (not strictly: once fixed it shows as XPASS in the summary, and its entry can go).
PENDING = {}


def public_modules():
    """pmctl and every module of its layers whose dotted name has no private part."""
    names = sorted(m.name for m in pkgutil.walk_packages(pmctl.__path__, "pmctl.")
                   if not any(part.startswith("_") for part in m.name.split(".")))
    return [pmctl] + [importlib.import_module(name) for name in names]


def public_callables():
    """Full names (module of definition + qualified name) of every public function and class."""
    found = {}
    for module in public_modules():
        for name in getattr(module, "__all__", []):
            obj = getattr(module, name)
            if callable(obj):
                found.setdefault(f"{obj.__module__}.{obj.__qualname__}", obj)
    return sorted(found)


PUBLIC = public_callables()


def test_public_api_is_found():
    modules = {m.__name__ for m in public_modules()}
    assert {"pmctl.paper.figures", "pmctl.studies.tuning", "pmctl.paper.scenarios",
            "pmctl.paper.report", "pmctl.model.laws", "pmctl.model.coefficients",
            "pmctl.blocks.diagram", "pmctl.sim.sampled.fast", "pmctl.studies.comparison.study",
            "pmctl.codegen.sil", "pmctl.identify.static"} <= modules
    for name in ("pmctl.blocks.loops.closed_loop", "pmctl.sim.simulate.simulate",
                 "pmctl.blocks.pbc.pbc_controller", "pmctl.paper.figures.fig05",
                 "pmctl.studies.tuning.tune_pid", "pmctl.paper.figures.FigureResult"):
        assert name in PUBLIC
    assert {"PR01", "PR02"} <= CHECKS


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=pytest.mark.xfail(reason=PENDING[name], strict=False))
    if name in PENDING else name for name in PUBLIC])
def test_docstring_passes_numpydoc_validation(name):
    errors = [f"{code}: {message}" for code, message in validate(name)["errors"]
              if code in CHECKS]
    assert errors == [], f"{name}:\n  " + "\n  ".join(errors)
