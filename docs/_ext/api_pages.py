"""Sphinx extension: API reference pages generated from the package's ``__all__`` lists.

Which objects are public is said once, in the code: ``pmctl.__all__`` and the
``__all__`` of every public submodule. When the configuration is read, before
Sphinx looks for source files, this extension turns those lists into one page
per submodule (its docstring and summary tables of its public objects) and an
index page, in ``docs/api/`` (not committed); autosummary then writes a page
per object from its docstring. A function added to an ``__all__`` therefore
appears in the reference without editing the docs.

Every object is documented once, in the module that defines it
(``pmctl.blocks.loops.closed_loop``), so that the references in its docstring resolve
as they do in Python, relative to that module. The short names that
``import pmctl`` provides (``pmctl.closed_loop``), which the docstrings and pages
use, are resolved to those pages by a ``missing-reference`` handler.

Four submodules have the name of the function they define (``pmctl.friction``,
``pmctl.metrics``, ``pmctl.reference``, ``pmctl.simulate``): ``pmctl.friction``
is the function, as in Python, so those modules are shown without being
declared as link targets.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

from sphinx.ext import autosummary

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


def public_modules(package):
    """The public submodules of ``package`` that declare ``__all__``.

    Parameters
    ----------
    package : module
        An imported package.

    Returns
    -------
    list of module
        Imported submodules whose name does not start with an underscore and
        that define ``__all__``, sorted by name.
    """
    found = []
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            module = importlib.import_module(f"{package.__name__}.{info.name}")
            if hasattr(module, "__all__"):
                found.append(module)
    return found


def build_pages(package_name):
    """Source text of every API page, and the short names to resolve.

    Parameters
    ----------
    package_name : str
        The package to document (``"pmctl"``).

    Returns
    -------
    pages : dict
        ``{"index.rst": text, "<package>.<module>.rst": text, ...}``.
    aliases : dict
        ``{"pmctl.closed_loop": "pmctl.blocks.loops.closed_loop", ...}``: each name of
        the package's ``__all__`` that is documented under its module.
    documented : set of str
        Full names of the objects that get a page of their own.
    long_values : list of str
        Full names of the constants whose value is too long to print on their
        page (:data:`LONG_VALUE`); their docstring says what they hold.
    """
    package = importlib.import_module(package_name)
    top = {name: getattr(package, name) for name in package.__all__}
    modules = public_modules(package)
    pages, aliases, documented, long_values = {}, {}, set(), []
    for module in modules:
        short = module.__name__.rpartition(".")[2]
        exported, own = [], []
        for name in module.__all__:
            obj = getattr(module, name)
            documented.add(f"{module.__name__}.{name}")
            if not callable(obj) and len(repr(obj)) > LONG_VALUE:
                long_values.append(f"{module.__name__}.{name}")
            if name in top and top[name] is obj and f"{package_name}.{name}" not in aliases:
                aliases[f"{package_name}.{name}"] = f"{module.__name__}.{name}"
                exported.append(name)
            else:
                own.append(name)
        text = _title(module.__name__) + f".. automodule:: {module.__name__}\n"
        if getattr(package, short) is not module:
            text += "   :no-index:\n\n" + f".. currentmodule:: {module.__name__}\n"
        text += "\n"
        if exported:
            text += _title(f"Also in ``{package_name}``", "-")
            text += f"Imported by ``import {package_name}`` as ``{package_name}.<name>``.\n\n"
            text += _autosummary(exported)
        if own:
            text += _title(f"Only in ``{module.__name__}``", "-") + _autosummary(own)
        pages[f"{module.__name__}.rst"] = text

    rest = [name for name in package.__all__ if f"{package_name}.{name}" not in aliases]
    index = _title("API reference") + INTRO + "\n" + f".. automodule:: {package_name}\n\n"
    index += _title(f"Everything in ``{package_name}``", "-")
    index += (f"The names that ``import {package_name}`` provides, each linked to its page "
              "in the module that defines it.\n\n")
    # relative to the package, by defining module: autosummary then reads a constant's
    # "#:" comment from the module that defines it
    prefix = len(package_name) + 1
    index += _autosummary([f"~{aliases[f'{package_name}.{name}'][prefix:]}"
                           for name in package.__all__ if name not in rest], toctree=False)
    if rest:
        index += _autosummary(rest)
    index += _title("Modules", "-")
    index += "".join(f"* :doc:`{m.__name__}`: {_summary(m)}.\n" for m in modules) + "\n"
    index += ".. toctree::\n   :hidden:\n\n" + "".join(f"   {m.__name__}\n" for m in modules)
    pages["index.rst"] = index
    documented.update(f"{package_name}.{name}" for name in rest)
    return pages, aliases, documented, long_values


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


def _generate(app, config):
    pages, aliases, documented, long_values = build_pages(config.api_pages_package)
    write_pages(Path(app.srcdir) / config.api_pages_folder, pages, documented)
    # read by _templates/autosummary/data.rst
    config.autosummary_context = {**config.autosummary_context, "long_values": long_values}
    ALIASES.clear()
    ALIASES.update(aliases)


def _resolve_short_name(app, env, node, contnode):
    """Resolve ``pmctl.closed_loop`` (or ``closed_loop`` within ``pmctl``) to its page."""
    if node.get("refdomain") != "py":
        return None
    target, module = node["reftarget"], node.get("py:module")
    for name in (target, f"{module}.{target}" if module else None):
        if name in ALIASES:
            return env.get_domain("py").resolve_xref(
                env, node["refdoc"], app.builder, node["reftype"], ALIASES[name],
                node, contnode)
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
    app.connect("config-inited", _generate)
    app.connect("missing-reference", _resolve_short_name)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
