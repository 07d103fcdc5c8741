"""Small intersphinx inventories written at build time, for a build without network.

Intersphinx normally downloads ``objects.inv`` from each project's documentation
site. The machines that build pmctl's documentation (developers' and CI's) reach
package registries only, so that download fails, and ``sphinx-build -n -W``
would then fail on every link into python-control, NumPy, SciPy or Matplotlib.
This module writes, for each of those projects, an inventory of just the
objects that pmctl's documentation refers to, with the URLs of the projects'
real online pages, so that every link in the built site still points at the
right page. A reference to an object missing here is an unresolved reference:
the nitpicky build fails, and the object belongs in :data:`OBJECTS`.

The files use the version 2 inventory format that Sphinx itself writes (four
header lines, then zlib-compressed lines ``name domain:role priority uri
dispname``).
"""

from __future__ import annotations

import zlib
from importlib.metadata import version
from pathlib import Path

#: python-control's release whose documentation the links point at: the
#: installed one, whose API is the one documented here.
CONTROL_VERSION = version("control")

#: ``{key: (project, version, base URL, [(name, "domain:role", relative URI, title)])}``.
#: The relative URI is joined to the base URL; ``$`` stands for the name.
OBJECTS = {
    "python": ("Python", "3", "https://docs.python.org/3/", [
        ("str", "py:class", "library/stdtypes.html#$", "-"),
        ("float", "py:class", "library/functions.html#$", "-"),
        ("int", "py:class", "library/functions.html#$", "-"),
        ("bool", "py:class", "library/functions.html#$", "-"),
        ("list", "py:class", "library/stdtypes.html#$", "-"),
        ("tuple", "py:class", "library/stdtypes.html#$", "-"),
        ("dict", "py:class", "library/stdtypes.html#$", "-"),
        ("object", "py:class", "library/functions.html#$", "-"),
        ("callable", "py:function", "library/functions.html#$", "-"),
        ("None", "py:data", "library/constants.html#$", "-"),
        ("True", "py:data", "library/constants.html#$", "-"),
        ("False", "py:data", "library/constants.html#$", "-"),
        ("ValueError", "py:exception", "library/exceptions.html#$", "-"),
        ("OSError", "py:exception", "library/exceptions.html#$", "-"),
        ("pathlib.Path", "py:class", "library/pathlib.html#$", "-"),
        ("collections.abc.Mapping", "py:class", "library/collections.abc.html#$", "-"),
        ("concurrent.futures.Executor", "py:class", "library/concurrent.futures.html#$", "-"),
        ("bltin-boolean-values", "std:label", "library/stdtypes.html#bltin-boolean-values",
         "Boolean Type - bool"),
    ]),
    "numpy": ("NumPy", "stable", "https://numpy.org/doc/stable/", [
        ("numpy", "py:module", "reference/index.html#module-numpy", "-"),
        ("numpy.ndarray", "py:class", "reference/generated/$.html#$", "-"),
        ("numpy.linspace", "py:function", "reference/generated/$.html#$", "-"),
        ("array_like", "std:term", "glossary.html#term-array_like", "array_like"),
    ]),
    "scipy": ("SciPy", "stable", "https://docs.scipy.org/doc/scipy/", [
        ("scipy.integrate.solve_ivp", "py:function", "reference/generated/$.html#$", "-"),
        ("scipy.integrate.trapezoid", "py:function", "reference/generated/$.html#$", "-"),
        ("scipy.optimize.minimize", "py:function", "reference/generated/$.html#$", "-"),
    ]),
    "matplotlib": ("Matplotlib", "stable", "https://matplotlib.org/stable/", [
        ("matplotlib.figure.Figure", "py:class", "api/_as_gen/$.html#$", "-"),
        ("matplotlib.figure.Figure.savefig", "py:method", "api/_as_gen/$.html#$", "-"),
        ("matplotlib.axes.Axes", "py:class", "api/_as_gen/$.html#$", "-"),
        ("matplotlib.pyplot.subplots", "py:function", "api/_as_gen/$.html#$", "-"),
    ]),
    "control": ("python-control", CONTROL_VERSION,
                f"https://python-control.readthedocs.io/en/{CONTROL_VERSION}/", [
        ("control.NonlinearIOSystem", "py:class", "generated/$.html#$", "-"),
        ("control.InterconnectedSystem", "py:class", "generated/$.html#$", "-"),
        ("control.InputOutputSystem", "py:class", "generated/$.html#$", "-"),
        ("control.TimeResponseData", "py:class", "generated/$.html#$", "-"),
        ("control.TimeResponseData.to_pandas", "py:method",
         "generated/control.TimeResponseData.html#$", "-"),
        ("control.interconnect", "py:function", "generated/$.html#$", "-"),
        ("control.input_output_response", "py:function", "generated/$.html#$", "-"),
        ("control.nlsys", "py:function", "generated/$.html#$", "-"),
        ("control.linearize", "py:function", "generated/$.html#$", "-"),
    ]),
    "pandas": ("pandas", "stable", "https://pandas.pydata.org/docs/", [
        ("pandas.DataFrame", "py:class", "reference/api/$.html#$", "-"),
    ]),
    "distributed": ("Dask.distributed", "stable", "https://distributed.dask.org/en/stable/", [
        ("dask.distributed.Client", "py:class", "api.html#distributed.Client", "-"),
    ]),
    "bokeh": ("Bokeh", "latest", "https://docs.bokeh.org/en/latest/", [
        ("bokeh.server.server.Server", "py:class", "docs/reference/server/server.html#$", "-"),
    ]),
}


def write_inventory(path, project, release, entries):
    """Write one inventory file in Sphinx's version 2 format.

    Parameters
    ----------
    path : pathlib.Path
        File to write; its folder is created if missing.
    project, release : str
        Project name and version recorded in the header.
    entries : list of tuple
        ``(name, "domain:role", relative URI, display title)``; ``$`` in the
        URI stands for the name, a title of ``-`` for the name itself.
    """
    header = ("# Sphinx inventory version 2\n"
              f"# Project: {project}\n"
              f"# Version: {release}\n"
              "# The remainder of this file is compressed using zlib.\n")
    body = "".join(f"{name} {kind} 1 {uri.replace('$', name)} {title}\n"
                   for name, kind, uri, title in entries)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = header.encode() + zlib.compress(body.encode())
    if not path.is_file() or path.read_bytes() != data:     # unchanged file: no rebuild
        path.write_bytes(data)


def intersphinx_mapping(folder):
    """Write every inventory of :data:`OBJECTS` into ``folder`` and map intersphinx to them.

    Parameters
    ----------
    folder : pathlib.Path
        Where the ``<key>.inv`` files go.

    Returns
    -------
    dict
        A value for Sphinx's ``intersphinx_mapping``: ``{key: (base URL, local
        inventory path)}``.
    """
    mapping = {}
    for key, (project, release, base, entries) in OBJECTS.items():
        path = Path(folder) / f"{key}.inv"
        write_inventory(path, project, release, entries)
        mapping[key] = (base, str(path))
    return mapping
