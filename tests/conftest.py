"""Shared helpers: blocks with closed-form behaviour for the loop tests."""

import os

import control as ct
import numpy as np
import pytest

from pmctl import TABLE1, reference

G = 9.81


def constant_force(d0, name="load"):
    """Disturbance block with output d = d0 [N] at all times."""
    return ct.nlsys(None, lambda t, x, u, params: np.array([d0]), inputs=[], outputs=["d"],
                    name=name)


def constant_reference(x_ref, name="reference"):
    """Reference source holding x_ref [m] with zero velocity and acceleration."""
    return reference(lambda t: (x_ref, 0.0, 0.0), name=name)


def muscle_force_by_hand(P, x, v, c, w):
    """Eq. 12-16 written out term by term; w = inflation weight (1 inflating, 0 deflating)."""
    p_star = (c["Km0"] - c["Kn0"]) / (c["Kn1"] - c["Km1"])
    K = c["Km0"] + c["Km1"] * P if P < p_star else c["Kn0"] + c["Kn1"] * P
    B = w * (c["B0i"] + c["B1i"] * P) + (1 - w) * (c["B0d"] + c["B1d"] * P)
    return c["F0"] + c["F1"] * P - B * v - K * x


def second_order_response(M, damping, stiffness, e0, de0, forcing=None, t=None):
    """Closed-form solution of M e'' + damping e' + stiffness e = f(t), e(0) = e0, e'(0) = de0.

    forcing: None (f = 0), ("const", F) or ("exp", F, a) for f = F exp(-a t).
    Characteristic roots are assumed real and distinct (true for the gains tested).
    """
    s1, s2 = np.roots([M, damping, stiffness])
    assert np.isreal(s1)
    assert np.isreal(s2)
    assert s1 != s2
    s1, s2 = float(np.real(s1)), float(np.real(s2))
    if forcing is None:
        part, dpart0, part0 = np.zeros_like(t), 0.0, 0.0
    elif forcing[0] == "const":
        c = forcing[1] / stiffness
        part, part0, dpart0 = np.full_like(t, c), c, 0.0
    else:
        _, F, a = forcing
        c = F / (M * a * a - damping * a + stiffness)
        part, part0, dpart0 = c * np.exp(-a * t), c, -a * c
    # homogeneous part A exp(s1 t) + B exp(s2 t) matching the initial conditions
    A, B = np.linalg.solve([[1.0, 1.0], [s1, s2]], [e0 - part0, de0 - dpart0])
    return A * np.exp(s1 * t) + B * np.exp(s2 * t) + part


@pytest.fixture
def nominal():
    return dict(TABLE1["C"])


# --- property-based tests -------------------------------------------------------------------
# CI (the CI runner sets CI=true) runs the large profile; a developer's run stays quick.
IN_CI = bool(os.environ.get("CI"))
HYPOTHESIS_EXAMPLES = {"run": 0}


def examples(ci, default):
    """Number of hypothesis examples for a property: ``ci`` in CI, ``default`` elsewhere."""
    return ci if IN_CI else default


def count_example():
    """Count one executed hypothesis example (reported at the end of the run)."""
    HYPOTHESIS_EXAMPLES["run"] += 1


def pytest_sessionfinish(session):
    """On a pytest-xdist worker, hand the count to the controller."""
    output = getattr(session.config, "workeroutput", None)
    if output is not None:
        output["hypothesis_examples"] = HYPOTHESIS_EXAMPLES["run"]


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """On the pytest-xdist controller, add up what each worker ran."""
    HYPOTHESIS_EXAMPLES["run"] += getattr(node, "workeroutput", {}).get("hypothesis_examples", 0)


def pytest_terminal_summary(terminalreporter):
    if HYPOTHESIS_EXAMPLES["run"]:
        profile = "ci" if IN_CI else "default"
        terminalreporter.write_line(
            f"hypothesis examples run: {HYPOTHESIS_EXAMPLES['run']} (profile {profile})")


# --- spreading the work over the workers -------------------------------------------------
# pyproject runs the suite with pytest-xdist's --dist loadscope: a module's tests stay on one
# worker, so its module-scoped fixtures are computed once. Modules whose tests share nothing
# are split into one unit per test instead, so that their long tests run side by side (the
# notebooks alone take about 3 minutes on one core, the pressure-noise fits about 5).
SPREAD = ("tests/test_notebooks.py", "tests/identify/test_identify_pressure_noise.py")

#: Units that take longest (pytest --durations), started first so that no worker is left
#: with a long one at the end; the rest follow in collection order (--no-loadscope-reorder).
LONGEST_FIRST = (
    "tests/identify/test_identify_dynamic.py",
    "tests/identify/test_identify_pressure_noise.py",
    "tests/identify/test_identify_steps.py",
    "tests/test_notebooks.py::test_notebook_executes[10_identification]",
    "tests/test_notebooks.py::test_notebook_executes[12_pneumatics]",
    "tests/codegen/test_codegen_pressure_sil.py",
    "tests/sim/test_sampled_fast.py",
    "tests/sim/test_properties.py",
    "tests/sim/test_reliability.py",
    "tests/paper/test_figures.py",
    "tests/app/test_app_browser.py",
    "tests/identify/test_identify_cli.py",
    "tests/test_notebooks.py::test_notebook_executes[09_realism]",
    "tests/test_notebooks.py::test_notebook_executes[08_monte_carlo]",
)


def _spread(nodeid):
    """Whether the test is a scheduling unit of its own (its module is in :data:`SPREAD`)."""
    return nodeid.split("::", 1)[0] in SPREAD


def _unit(nodeid):
    """The scheduling unit of a test: its module, or the test itself in a SPREAD module."""
    return nodeid if _spread(nodeid) else nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(items):
    """The longest units first (a stable sort: the others keep their order).

    A test of a :data:`SPREAD` module is ranked by its own id, else by its module's.
    """
    rank = {unit: i for i, unit in enumerate(LONGEST_FIRST)}

    def key(item):
        unit = _unit(item.nodeid)
        return rank.get(unit, rank.get(item.nodeid.split("::", 1)[0], len(rank)))
    items.sort(key=key)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """Loadscope scheduling, with every test of the :data:`SPREAD` modules a unit of its own."""
    if config.getoption("dist") != "loadscope":
        return None
    from xdist.scheduler import LoadScopeScheduling  # noqa: PLC0415 - only with xdist

    class Spread(LoadScopeScheduling):
        def _split_scope(self, nodeid):
            return nodeid if _spread(nodeid) else super()._split_scope(nodeid)

    return Spread(config, log)
