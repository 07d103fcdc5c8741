"""The package's layers: every import runs downward, and no module imports itself round a circle.

The layers, lowest first (a module may import from its own layer and from lower ones):

    private helpers (pmctl/_*.py) <- model <- blocks <- codegen <- sim
        <- {identify, studies} <- {app, paper} <- cli <- pmctl/__init__

Layers of one rank (identify and studies, app and paper) do not import each other.
Every import counts: at module level and inside functions, absolute and relative.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import pmctl

PACKAGE = Path(__file__).resolve().parents[1] / "pmctl"

#: Rank of each layer, by module prefix (the longest prefix decides).
LAYERS = {
    "pmctl._cli": 0,
    "pmctl._progress": 0,
    "pmctl._vector": 0,
    "pmctl._version": 0,
    "pmctl.model": 1,
    "pmctl.blocks": 2,
    "pmctl.codegen": 3,
    "pmctl.sim": 4,
    "pmctl.identify": 5,
    "pmctl.studies": 5,
    "pmctl.app": 6,
    "pmctl.paper": 6,
    "pmctl.cli": 7,
    "pmctl.__main__": 8,
    "pmctl": 9,         # the package's __init__: the public names of every layer
}


def module_names(root: Path) -> dict[str, Path]:
    """``{module name: file}`` for every ``.py`` file of the package at ``root``."""
    found = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def _target(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def import_edges(root: Path) -> dict[str, dict[str, int]]:
    """``{importer: {imported module: line}}`` for every import of the package at ``root``.

    ``from a import b`` counts as an import of ``a.b`` when that is a module of
    the package, else of ``a``. Imports inside functions count.
    """
    modules = module_names(root)
    package = root.name
    edges: dict[str, dict[str, int]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        found = edges.setdefault(name, {})
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _target(node, name, path.name == "__init__.py")
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            else:
                continue
            for target in targets:
                if (target == package or target.startswith(package + ".")) and target != name:
                    found.setdefault(target, node.lineno)
    return edges


def layer(module: str, layers: dict[str, int]) -> str:
    """The layer (a key of ``layers``) that ``module`` belongs to."""
    matches = [p for p in layers if module == p or module.startswith(p + ".")]
    if not matches:
        raise KeyError(module)
    return max(matches, key=len)


def upward_imports(edges, files, layers=LAYERS) -> list[str]:
    """One line for each import that does not run downward, naming both files."""
    found = []
    for importer, targets in sorted(edges.items()):
        here = layer(importer, layers)
        for target, line in sorted(targets.items()):
            there = layer(target, layers)
            if there == here:
                continue
            if layers[there] >= layers[here]:
                way = "upward" if layers[there] > layers[here] else "sideways"
                found.append(f"{files[importer]}:{line} imports {files[target]} ({way}: "
                             f"{here} is below or beside {there})")
    return found


def import_circles(edges, files) -> list[str]:
    """One line for each circle of imports, naming the two files that close it."""
    found, state = [], {}

    def visit(module, path):
        state[module] = "open"
        for target in sorted(edges.get(module, {})):
            if target not in edges:
                continue
            if state.get(target) == "open":
                circle = [*path[path.index(target):], target]
                found.append(f"{files[module]}:{edges[module][target]} imports "
                             f"{files[target]}, which imports it back through "
                             f"{' -> '.join(circle)}")
            elif target not in state:
                visit(target, [*path, target])
        state[module] = "done"

    for module in sorted(edges):
        if module not in state:
            visit(module, [module])
    return found


def test_every_module_has_a_layer():
    for module in module_names(PACKAGE):
        assert layer(module, LAYERS), module


def test_the_top_holds_only_the_public_names_the_cli_and_private_helpers():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    extra = [n for n in top if n not in ("__init__.py", "__main__.py", "cli.py")
             and not n.startswith("_")]
    assert extra == []


#: The layer packages, each with an ``__all__`` of its modules' public names.
LAYER_PACKAGES = ("pmctl.model", "pmctl.blocks", "pmctl.codegen", "pmctl.sim", "pmctl.sim.sampled",
                  "pmctl.identify", "pmctl.studies", "pmctl.studies.comparison", "pmctl.app",
                  "pmctl.paper")


@pytest.mark.parametrize("name", ["pmctl", *LAYER_PACKAGES])
def test_every_public_name_imports(name):
    package = importlib.import_module(name)
    missing = [n for n in package.__all__ if not hasattr(package, n)]
    assert missing == []
    assert len(set(package.__all__)) == len(package.__all__)


def test_the_main_entry_points_are_where_the_docs_say():
    from pmctl.studies import monte_carlo, sweep, tune  # noqa: PLC0415

    assert {"simulate", "simulate_sampled", "simulate_batch", "closed_loop",
            "paper_loop"} <= set(pmctl.__all__)
    assert (pmctl.simulate_sampled.__module__, pmctl.simulate_batch.__module__) == (
        "pmctl.sim.sampled.simulate", "pmctl.sim.batch")
    assert [f.__module__ for f in (monte_carlo, sweep, tune)] == [
        "pmctl.studies.montecarlo", "pmctl.studies.montecarlo", "pmctl.studies.tuning"]


def test_imports_run_downward_only():
    edges, files = import_edges(PACKAGE), module_names(PACKAGE)
    assert upward_imports(edges, files) == []


def test_no_import_circles():
    edges, files = import_edges(PACKAGE), module_names(PACKAGE)
    assert import_circles(edges, files) == []


def _package(tmp_path, sources):
    root = tmp_path / "pmctl"
    for name, text in sources.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


@pytest.mark.parametrize("statement", ["from ..sim.simulate import simulate",
                                       "import pmctl.sim.simulate",
                                       "from pmctl.sim import simulate"])
def test_an_upward_import_is_found_with_both_files(tmp_path, statement):
    root = _package(tmp_path, {
        "__init__.py": "", "model/__init__.py": "", "sim/__init__.py": "",
        "sim/simulate.py": "from ..model.laws import force\n",
        "model/laws.py": f"def force():\n    {statement}  # inside a function counts too\n",
    })
    edges, files = import_edges(root), module_names(root)
    found = upward_imports(edges, files)
    assert len(found) == 1
    assert "model/laws.py:2 imports" in found[0]
    assert "sim/simulate.py" in found[0] or "sim/__init__.py" in found[0]
    assert "upward" in found[0]


def test_a_sideways_import_between_layers_of_one_rank_is_found(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "", "app/__init__.py": "from ..paper import figures\n",
        "paper/__init__.py": "", "paper/figures.py": "",
    })
    found = upward_imports(import_edges(root), module_names(root))
    assert len(found) == 1
    assert "app/__init__.py:1 imports" in found[0]
    assert "paper/figures.py" in found[0]
    assert "sideways" in found[0]


def test_a_circle_is_found_with_the_two_files_that_close_it(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "", "sim/__init__.py": "",
        "sim/metrics.py": "from .simulate import signal\n",
        "sim/simulate.py": "def f():\n    from .metrics import window\n",
    })
    edges, files = import_edges(root), module_names(root)
    assert upward_imports(edges, files) == []
    found = import_circles(edges, files)
    assert len(found) == 1
    assert "sim/simulate.py:2 imports" in found[0]
    assert "sim/metrics.py" in found[0]
