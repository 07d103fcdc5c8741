"""The tuner's export bar: the loop as Python, the settings as JSON, the controller as C or FMU.

:class:`ExportBar` is a row of Panel ``FileDownload`` buttons for the settings the page
shows now: ``pmctl_loop.py`` (:func:`~pmctl.app.python_snippet`), ``pmctl_tuner.json``,
``pmctl_ctrl_c.zip`` (:func:`pmctl.app.deploy.c_code`) and ``pmctl_ctrl.fmu``
(:func:`pmctl.app.deploy.fmu`), with a line under it (id ``pmctl-export``) that says
what the last download held, or why C code or an FMU cannot be made and what to change.
"""

from __future__ import annotations

import html
import io

import panel as pn

from .export import python_snippet

__all__ = ["ExportBar"]

_STYLE = {"ok": "color:#0f5132", "refused": "color:#842029", "note": "color:#555"}


class ExportBar:
    """Download buttons for the current settings, and what the last download was.

    Parameters
    ----------
    settings : callable
        ``settings()`` gives the page's current :class:`~pmctl.app.TunerSettings`.

    Notes
    -----
    ``layout`` is the Panel row; ``c_button`` and ``fmu_button`` the C code's and the
    FMU's ``FileDownload``; ``message`` the pane with the id ``pmctl-export``.
    """

    def __init__(self, settings):
        self._settings = settings
        self.message = pn.pane.HTML("", sizing_mode="stretch_width", margin=(0, 10))
        button = {"color": "light", "width": 150, "margin": (2, 4)}
        self.c_button = pn.widgets.FileDownload(
            callback=lambda: self._code("c_code"), filename="pmctl_ctrl_c.zip",
            label="C code (.zip)", **button)
        self.fmu_button = pn.widgets.FileDownload(
            callback=lambda: self._code("fmu"), filename="pmctl_ctrl.fmu", label="FMU",
            **button)
        self.py_button = pn.widgets.FileDownload(
            callback=lambda: io.StringIO(python_snippet(self._settings())),
            filename="pmctl_loop.py", label="Python script", **button)
        self.json_button = pn.widgets.FileDownload(
            callback=lambda: io.StringIO(self._settings().to_json()),
            filename="pmctl_tuner.json", label="settings (.json)", **button)
        self.layout = pn.Column(
            pn.Row(pn.pane.HTML("<b>Export</b>", margin=(8, 4)), self.c_button,
                   self.fmu_button, self.py_button, self.json_button),
            self.message, sizing_mode="stretch_width", margin=0)

    def enable(self, settings):
        """Enable C code and FMU only where :mod:`pmctl.codegen` can write them."""
        from .deploy import CODE_CONTROLLERS  # noqa: PLC0415 - pmctl.codegen on first use

        why = None
        if not settings.sampled:
            why = ("C code and FMU run the controller at a sample period: choose Ts > 0 "
                   "under 'Realistic rig'")
        elif settings.controller not in CODE_CONTROLLERS:
            why = (f"C code and FMU exist for {', '.join(CODE_CONTROLLERS)}: choose one of "
                   "those controllers")
        self.c_button.disabled = self.fmu_button.disabled = why is not None
        if why is not None:
            self._say("note", why)
        elif "data-kind='note'" in self.message.object:
            self._say("note", "")

    def _code(self, what):
        from . import deploy  # noqa: PLC0415 - pmctl.codegen on first use
        from .failures import explain  # noqa: PLC0415

        settings = self._settings()
        try:
            download = getattr(deploy, what)(settings)
        except Exception as exc:     # shown in the page, then the download is not made
            failure = explain(settings, str(exc) or type(exc).__name__)
            self._say("refused", f"{failure.cause}. Way out: {failure.way_out}")
            raise
        gains = ", ".join(f"{k} = {v:.4g}" for k, v in settings.gains.items()) or "defaults"
        text = (f"{download.filename} ({len(download.data)} bytes): {settings.controller} at "
                f"Ts = {1e3 * settings.Ts:.4g} ms, gains {gains}")
        if download.warnings:
            text += ". Warning: " + "; ".join(download.warnings)
        self._say("ok", text)
        return io.BytesIO(download.data)

    def _say(self, kind, text):
        self.message.object = (f"<small id='pmctl-export' data-kind='{kind}' "
                               f"style='{_STYLE[kind]}'>{html.escape(text)}</small>"
                               if text else "")
