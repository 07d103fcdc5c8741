"""The tuner's controller for the rig: C code (a zip) and an FMU, through :mod:`pmctl.codegen`.

:func:`c_code` writes the C99 code of the page's controller (and observer) with its
current gains, masses and coefficient set at its sample period Ts
(:func:`pmctl.codegen.generate_c` on the loop of :func:`~pmctl.app.build_loop`) and packs
``<prefix>.h``, ``<prefix>.c``, ``<prefix>.json`` and the page's settings into a zip;
:func:`fmu` compiles the same code into an FMI 2.0 Co-Simulation FMU
(:func:`pmctl.codegen.export_fmu`, with the system's C compiler). Both refuse what the
code generator refuses (a continuous run, a controller it has no C for, a Ts at which the
linearised loop is unstable) with a message that names the way out.
"""

from __future__ import annotations

import io
import tempfile
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from ..codegen import export_fmu, generate_c
from .runs import build_loop

__all__ = ["CODE_CONTROLLERS", "PREFIX", "Download", "c_code", "fmu"]

#: Controllers :func:`pmctl.codegen.generate_c` writes C for.
CODE_CONTROLLERS = ("pbc", "pbcndo", "pid")
#: Prefix of the generated files and C names.
PREFIX = "pmctl_ctrl"


@dataclass
class Download:
    """A file for the page to hand to the browser.

    Parameters
    ----------
    data : bytes
        The file's content.
    filename : str
        Its name.
    warnings : list of str
        Warnings of the code generator (a Ts near its stability limit).
    """

    data: bytes
    filename: str
    warnings: list = field(default_factory=list)


def _check(settings):
    s = settings.check()
    if not s.sampled:
        raise ValueError("C code runs the controller at a sample period: choose a sample "
                         "period Ts > 0 s under 'Realistic rig' (the continuous run has none)")
    if s.controller not in CODE_CONTROLLERS:
        raise ValueError(f"pmctl.codegen writes C for {', '.join(CODE_CONTROLLERS)}, not "
                         f"{s.controller!r}: choose one of those controllers")
    return s


def _generate(settings, out_dir):
    s = _check(settings)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = generate_c(build_loop(s), Ts=s.Ts, out_dir=out_dir, prefix=PREFIX,
                          params=dict(s.gains))
    return code, list(dict.fromkeys(str(w.message) for w in caught))


def c_code(settings):
    """The C code of the controller of ``settings``, as a zip.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The page's settings (``Ts > 0``; controller pbc, pbcndo or pid).

    Returns
    -------
    Download
        ``pmctl_ctrl_c.zip`` holding ``pmctl_ctrl.h``, ``pmctl_ctrl.c``,
        ``pmctl_ctrl.json`` (the parameters and the stability check) and
        ``pmctl_tuner.json`` (the page's settings).

    Raises
    ------
    ValueError
        For a continuous run, a controller without C code, or what
        :func:`pmctl.codegen.generate_c` refuses (an unstable Ts, a bad parameter).
    """
    with tempfile.TemporaryDirectory(prefix="pmctl-c-") as tmp:
        _, messages = _generate(settings, tmp)
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(Path(tmp).iterdir()):
                archive.write(path, path.name)
            archive.writestr("pmctl_tuner.json", settings.to_json())
    return Download(buffer.getvalue(), f"{PREFIX}_c.zip", messages)


def fmu(settings):
    """An FMI 2.0 Co-Simulation FMU of the controller of ``settings``.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        As for :func:`c_code`.

    Returns
    -------
    Download
        ``pmctl_ctrl.fmu``, built by :func:`pmctl.codegen.export_fmu`.

    Raises
    ------
    ValueError
        As :func:`c_code`.
    ImportError
        Without FMPy (its FMI headers).
    pmctl.codegen.CompilerError
        Without a C compiler.
    """
    with tempfile.TemporaryDirectory(prefix="pmctl-fmu-") as tmp:
        code, messages = _generate(settings, Path(tmp) / "code")
        path = export_fmu(code, Path(tmp) / f"{PREFIX}.fmu")
        return Download(Path(path).read_bytes(), f"{PREFIX}.fmu", messages)
