"""Sphinx extension: API reference pages generated from the package's ``__all__`` lists.

Which objects are public is said once, in the code: ``pmctl.__all__`` and the
``__all__`` of every public module and package of its layers, at any depth
(public: no part of the dotted name starts with an underscore; pytest's
``conftest`` files are not part of the package). When the configuration is
read, before Sphinx looks for source files, this extension walks the package
recursively and turns those lists into pages in ``docs/api/`` (not committed):

- the index: the top package's docstring, "Everything in ``pmctl``" (each name
  of ``pmctl.__all__`` linked to its page), and the layers in the order of
  ``api_pages_layers`` (lowest first), then the other public modules of the top;
- one page per package (``pmctl.blocks``, ``pmctl.sim.sampled``): its
  docstring, a table of the names of its ``__all__`` linked to their pages, and
  a toctree of its public modules and packages;
- one page per module (``pmctl.blocks.loops``): its docstring and the objects
  it documents, grouped by the shortest other module that lists them
  ("Also in ``pmctl``", "Also in ``pmctl.blocks``", "Only in ...").

Autosummary then writes a page per object from its docstring. A function added
to an ``__all__`` therefore appears in the reference without editing the docs.

Every object is documented once, on the page of the module that defines it
(``pmctl.blocks.loops.closed_loop``), so that the references in its docstring
resolve as they do in Python, relative to that module; the one-line summaries
in the tables of other pages are read relative to that module too. An object
defined in a private module (``pmctl.identify._stats.Estimates``) is
documented on the nearest public package that lists it
(``pmctl.identify.Estimates``). A ``missing-reference`` handler resolves the
other names of an object to its page: the short names that the packages
re-export (``pmctl.closed_loop``, ``pmctl.blocks.closed_loop``,
``pmctl.sim.sampled.simulate_sampled``, ``pmctl.studies.monte_carlo``), which the
docstrings and pages use, and a public object that a module imports
(``Estimates`` in a docstring of ``pmctl.identify.static``).

Some modules have the name of a function they define (``pmctl.blocks.friction``,
``pmctl.blocks.reference``, ``pmctl.sim.metrics``, ``pmctl.sim.simulate``,
``pmctl.identify.excitation``): ``pmctl.sim.simulate`` is the function, as in
Python, so those modules are shown without being declared as link targets
(``:no-index:``); a ``:mod:`` reference to one of them still reaches its page.
"""

from __future__ import annotations

import ast
import functools
import importlib
import inspect
import pkgutil
import sys
from pathlib import Path

from docutils import nodes
from sphinx.addnodes import pending_xref
from sphinx.ext import autosummary
from sphinx.util.nodes import make_refnode

INTRO = """\
Every public function, class and constant of pmctl, generated from its
docstring. All quantities are in SI units: m, m/s, Pa, N, kg, s. The blocks
are :class:`control.NonlinearIOSystem` objects of python-control, loops are
:class:`control.InterconnectedSystem` objects and responses
:class:`control.TimeResponseData` objects.
"""


def _summary(module):
    doc = inspect.getdoc(module) or ""
    return doc.splitlines()[0].rstrip(".") if doc else ""


def _title(text, char="="):
    return f"{text}\n{char * len(text)}\n\n"


#: Longest ``repr`` of a constant that its page prints [characters].
LONG_VALUE = 200


def _autosummary(names, toctree=True):
    head = ".. autosummary::\n" + ("   :toctree: generated\n" if toctree else "")
    return head + "\n" + "".join(f"   {name}\n" for name in names) + "\n"


def _relative(name, module):
    # autosummary reads the names of a table relative to the page's module (and warns
    # of an import cycle when the module is repeated); a constant's "#:" comment is then
    # read from the module that defines it
    return name.removeprefix(f"{module}.")


def _is_package(module):
    return hasattr(module, "__path__")


def public_modules(package):
    """The public modules and packages below ``package`` that declare ``__all__``.

    Parameters
    ----------
    package : module
        An imported package.

    Returns
    -------
    list of module
        Imported modules and packages at any depth below ``package`` whose
        dotted name has no part starting with an underscore and that define
        ``__all__``, parents before their modules, each level sorted by name.
        pytest's ``conftest`` files are skipped (not imported); public packages
        without ``__all__`` are searched all the same.
    """
    found = []
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name == "conftest":
            continue
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        if hasattr(module, "__all__"):
            found.append(module)
        if info.ispkg:
            found.extend(public_modules(module))
    return found


@functools.cache
def _imported_names(module_name):
    """``{name: (absolute module name, name there)}`` of a module's top-level imports."""
    module = sys.modules[module_name]
    try:
        tree = ast.parse(inspect.getsource(module))
    except (OSError, TypeError):
        return {}
    parts = module_name.split(".")
    base = parts if _is_package(module) else parts[:-1]
    found = {}
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            start = base[: len(base) - node.level + 1] if node.level else []
            source = ".".join([*start, *([node.module] if node.module else [])])
            for alias in node.names:
                found[alias.asname or alias.name] = (source, alias.name)
    return found


def defining_module(module, name):
    """The module that defines ``module.name``, and the object's name there.

    Parameters
    ----------
    module : module
        A module that has ``name``, defined there or imported.
    name : str
        The attribute.

    Returns
    -------
    module : module
        A class or function is defined where its ``__module__`` says; any
        other object (a constant) where the chain of ``from ... import`` of
        ``name`` ends, read from the modules' source.
    name : str
        Its name in that module (an import may rename it).
    """
    obj = getattr(module, name)
    if inspect.isclass(obj) or inspect.isroutine(obj):
        home = sys.modules.get(getattr(obj, "__module__", None) or "")
        if home is not None and getattr(home, obj.__name__, None) is obj:
            return home, obj.__name__
    source, there = _imported_names(module.__name__).get(name, (None, None))
    if source is not None:
        try:
            imported = importlib.import_module(source)
        except ImportError:
            imported = None
        if imported is not None and getattr(imported, there, None) is obj:
            return defining_module(imported, there)
    return module, name


class Reference:
    """The public modules of a package, and where each of their objects is documented.

    Parameters
    ----------
    package_name : str
        The package to document (``"pmctl"``).

    Attributes
    ----------
    modules : list of module
        The package, then :func:`public_modules` of it.
    listed : dict
        ``{(defining module, name): [(module, name), ...]}``: the ``__all__``
        entries that name each object.
    homes : dict
        ``{(defining module, name): (module, name)}``: where each object is
        documented; its defining module if that is public and lists it, else
        the nearest public package above that lists it.
    """

    def __init__(self, package_name):
        self.package = importlib.import_module(package_name)
        self.modules = [self.package, *public_modules(self.package)]
        self.by_name = {m.__name__: m for m in self.modules}
        self.listed = {}
        for module in self.modules:
            for name in module.__all__:
                self.listed.setdefault(self.definer(module, name), []).append(
                    (module.__name__, name))
        self.homes = {}
        for (where, own), entries in self.listed.items():
            home = where
            while home and (home, own) not in entries:
                home = home.rpartition(".")[0]
            self.homes[where, own] = (home, own) if home else entries[0]

    @staticmethod
    def definer(module, name):
        """``(module name, name)`` of the definition of ``module.name``."""
        found, own = defining_module(module, name)
        return found.__name__, own

    def full(self, module, name):
        """Full name under which ``module.name`` is documented."""
        return ".".join(self.homes[self.definer(module, name)])

    def children(self, module):
        """The public modules and packages directly in ``module``."""
        return [m for m in self.modules if m.__name__.rpartition(".")[0] == module.__name__]

    def aliases(self):
        """``{listed name: documented name}`` of the names listed away from their page."""
        found = {}
        for entries in self.listed.values():
            for where, name in entries:
                target = self.full(self.by_name[where], name)
                if f"{where}.{name}" != target:
                    found[f"{where}.{name}"] = target
        return found

    def objects(self):
        """``{(id(object), name): documented name}`` of every public object."""
        return {(id(getattr(self.by_name[home], name)), name): f"{home}.{name}"
                for home, name in self.homes.values()}


def _module_page(ref, module, documented, long_values):
    here = module.__name__
    parent, _, short = here.rpartition(".")
    text = _title(here) + f".. automodule:: {here}\n"
    shadowed = getattr(sys.modules[parent], short) is not module
    if shadowed:        # the package's attribute of the module's name is a function
        text += "   :no-index:\n\n" + f".. currentmodule:: {here}\n"
    text += "\n"
    own, others = {}, []
    for name in module.__all__:
        key = ref.definer(module, name)
        if ref.homes[key] != (here, name):
            others.append(f"~{_relative(ref.full(module, name), here)}")
            continue
        documented.add(f"{here}.{name}")
        obj = getattr(module, name)
        if not callable(obj) and len(repr(obj)) > LONG_VALUE:
            long_values.append(f"{here}.{name}")
        # grouped by the shortest other module that lists it: pmctl, then its layer
        also = sorted((w for w, _ in ref.listed[key] if w != here),
                      key=lambda w: (w.count("."), w))
        own.setdefault(also[0] if also else None, []).append(name)
    for where, names in sorted(own.items(),
                               key=lambda kv: (kv[0] is None, (kv[0] or "").count("."))):
        if where is None:
            text += _title(f"Only in ``{here}``", "-")
        else:
            text += _title(f"Also in ``{where}``", "-")
            text += f"Imported by ``import {where}`` as ``{where}.<name>``.\n\n"
        text += _autosummary(names)
    children = ref.children(module)
    if others:
        text += _title(f"From the modules of ``{here}``" if children else "Defined elsewhere",
                       "-")
        text += "Each linked to its page in the module that defines it.\n\n"
        text += _autosummary(others, toctree=False)
    text += _modules_section("Modules", children)
    return text, shadowed


def _index_page(ref, layers, documented):
    package, package_name = ref.package, ref.package.__name__
    top = ref.children(package)
    order = {f"{package_name}.{layer}": i for i, layer in enumerate(layers)}
    layer_packages = sorted((m for m in top if _is_package(m)),
                            key=lambda m: (order.get(m.__name__, len(order)), m.__name__))
    top_modules = [m for m in top if not _is_package(m)]
    rest = [name for name in package.__all__
            if ref.homes[ref.definer(package, name)] == (package_name, name)]
    documented.update(f"{package_name}.{name}" for name in rest)
    text = _title("API reference") + INTRO + "\n" + f".. automodule:: {package_name}\n\n"
    text += _title(f"Everything in ``{package_name}``", "-")
    text += (f"The names that ``import {package_name}`` provides, each linked to its page "
             "in the module that defines it.\n\n")
    text += _autosummary([f"~{_relative(ref.full(package, name), package_name)}"
                          for name in package.__all__ if name not in rest], toctree=False)
    if rest:
        text += _autosummary(rest)
    text += _modules_section("Layers", layer_packages, toctree=False)
    text += _modules_section("Modules", top_modules, toctree=False)
    text += ".. toctree::\n   :hidden:\n\n" + "".join(
        f"   {m.__name__}\n" for m in [*layer_packages, *top_modules])
    return text


def build_pages(package_name, layers=()):
    """Source text of every API page, and the names to resolve.

    Parameters
    ----------
    package_name : str
        The package to document (``"pmctl"``).
    layers : sequence of str
        Names of the package's subpackages in the order the index lists them
        (lowest layer first); subpackages not named follow, sorted by name.

    Returns
    -------
    pages : dict
        ``{"index.rst": text, "<package>.<module>.rst": text, ...}``.
    aliases : dict
        ``{"pmctl.closed_loop": "pmctl.blocks.loops.closed_loop", ...}``: each
        name of an ``__all__`` that is documented under another module.
    documented : set of str
        Full names of the objects that get a page of their own.
    long_values : list of str
        Full names of the constants whose value is too long to print on their
        page (:data:`LONG_VALUE`); their docstring says what they hold.
    shadowed : list of str
        The modules shown without being declared as link targets (their
        package's attribute of that name is a function).
    objects : dict
        ``{(id(object), name): documented name}`` of every public object.
    """
    ref = Reference(package_name)
    pages, documented, long_values, shadowed = {}, set(), [], []
    for module in ref.modules[1:]:
        text, hidden = _module_page(ref, module, documented, long_values)
        pages[f"{module.__name__}.rst"] = text
        if hidden:
            shadowed.append(module.__name__)
    pages["index.rst"] = _index_page(ref, layers, documented)
    return pages, ref.aliases(), documented, long_values, shadowed, ref.objects()


def _modules_section(title, modules, toctree=True):
    if not modules:
        return ""
    text = _title(title, "-")
    text += "".join(f"* :doc:`{m.__name__}`: {_summary(m)}.\n" for m in modules) + "\n"
    if toctree:
        text += ".. toctree::\n   :hidden:\n\n" + "".join(f"   {m.__name__}\n" for m in modules)
        text += "\n"
    return text


def write_pages(folder, pages, documented):
    """Write ``pages`` into ``folder``, leaving unchanged files untouched.

    Parameters
    ----------
    folder : pathlib.Path
        Output folder, created if missing. Pages there of modules and objects
        that are no longer public (including autosummary's pages in
        ``generated/``) are removed.
    pages : dict
        ``{file name: text}``.
    documented : set of str
        Full names of the objects whose autosummary pages may stay.
    """
    folder.mkdir(parents=True, exist_ok=True)
    for stale in folder.glob("*.rst"):
        if stale.name not in pages:
            stale.unlink()
    for stale in folder.glob("generated/*.rst"):
        if stale.stem not in documented:
            stale.unlink()
    for name, text in pages.items():
        path = folder / name
        if not path.is_file() or path.read_text() != text:    # unchanged file: no re-read
            path.write_text(text)


# The docstrings cite "eq. 38" and "Fig. 2": not ends of sentences for the one-line
# summaries of autosummary's tables.
autosummary.WELL_KNOWN_ABBREVIATIONS = (*autosummary.WELL_KNOWN_ABBREVIATIONS,
                                        "eq.", "Fig.", "Figs.")

#: Short name -> documented name, filled when the configuration is read.
ALIASES: dict[str, str] = {}
#: ``(id(object), name)`` -> documented name of every public object, filled with
#: :data:`ALIASES`.
OBJECTS: dict[tuple[int, str], str] = {}
#: Module shown without being a link target -> its page, filled with :data:`ALIASES`.
MODULE_PAGES: dict[str, str] = {}


def _generate(app, config):
    pages, aliases, documented, long_values, shadowed, objects = build_pages(
        config.api_pages_package, config.api_pages_layers)
    write_pages(Path(app.srcdir) / config.api_pages_folder, pages, documented)
    # read by _templates/autosummary/data.rst
    config.autosummary_context = {**config.autosummary_context, "long_values": long_values}
    ALIASES.clear()
    ALIASES.update(aliases)
    OBJECTS.clear()
    OBJECTS.update(objects)
    MODULE_PAGES.clear()
    MODULE_PAGES.update({name: f"{config.api_pages_folder}/{name}" for name in shadowed})


def _summaries_in_context(app, doctree):
    """Read each summary of an autosummary table as the object's own page reads it.

    A table lists objects of other modules (a package's page, the index), and the
    references in their one-line summaries resolve, like their docstrings, relative
    to the module that documents them, not to the module of the page with the table.
    """
    homes = {name: name.rpartition(".")[0] for name in OBJECTS.values()}
    for table in doctree.findall(autosummary.autosummary_table):
        for row in table.findall(nodes.row):
            name, *summary = row.children
            target = next(iter(name.findall(pending_xref)), None)
            module = homes.get(target["reftarget"]) if target is not None else None
            if module is None:
                continue
            for entry in summary:
                for xref in entry.findall(pending_xref):
                    xref["py:module"] = module


def _imported_object(name, package):
    """The documented name of the public object that Python finds at ``name``, if any.

    ``pmctl.app.page.TunerSettings`` (imported there) is
    ``pmctl.app.settings.TunerSettings``.
    """
    if not name.startswith(f"{package}."):
        return None
    parts = name.split(".")
    for split in range(len(parts) - 1, 0, -1):
        obj = sys.modules.get(".".join(parts[:split]))
        if obj is not None:
            break
    else:
        return None
    for attr in parts[split:]:
        obj = getattr(obj, attr, None)
    return OBJECTS.get((id(obj), parts[-1])) if obj is not None else None


def _resolve_short_name(app, env, node, contnode):
    """Resolve ``pmctl.closed_loop`` (or ``closed_loop`` within ``pmctl``) to its page.

    The same for every name listed in an ``__all__`` away from its page
    (``pmctl.blocks.closed_loop``, ``pmctl.sim.sampled.simulate_sampled``) and
    for a public object imported into the module of a docstring (``Estimates``
    in ``pmctl.identify.static``); a module reference to a module shown without being a
    link target (``pmctl.sim.simulate``) goes to its page.
    """
    if node.get("refdomain") != "py":
        return None
    target, module = node["reftarget"], node.get("py:module")
    for name in (target, f"{module}.{target}" if module else None):
        if node["reftype"] == "mod" and name in MODULE_PAGES:
            return make_refnode(app.builder, node["refdoc"], MODULE_PAGES[name], "",
                                contnode, name)
        found = ALIASES.get(name) or (
            _imported_object(name, app.config.api_pages_package) if name else None)
        if found is not None:
            return env.get_domain("py").resolve_xref(
                env, node["refdoc"], app.builder, node["reftype"], found, node, contnode)
    return None


def setup(app):
    """Register the extension's settings and event handlers.

    Parameters
    ----------
    app : sphinx.application.Sphinx
        The Sphinx application.

    Returns
    -------
    dict
        Extension metadata.
    """
    app.add_config_value("api_pages_package", "", "env")
    app.add_config_value("api_pages_folder", "api", "env")
    app.add_config_value("api_pages_layers", [], "env")
    app.connect("config-inited", _generate)
    app.connect("doctree-read", _summaries_in_context)
    app.connect("missing-reference", _resolve_short_name)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
