"""The tuner's page: Panel widgets and Bokeh plots around :mod:`pmctl.app.runs`.

The page only reads its widgets into a :class:`~pmctl.app.TunerSettings`, hands
them to a :class:`~pmctl.app.Runner` and draws what comes back; every number it
shows comes from :func:`~pmctl.app.run_settings`. Elements the browser tests read
carry ids: ``pmctl-status`` (attributes ``data-request``, ``data-shown`` and
``data-state``: running, done or failed), ``pmctl-error``, ``pmctl-metrics`` (a row
per metric with ``data-key``, cells ``current`` and ``baseline``), ``pmctl-warnings``
(the run's warnings), ``pmctl-snippet`` and ``pmctl-json``; the plots' data sources are
named ``pmctl-current`` and ``pmctl-baseline``.
"""

from __future__ import annotations

import asyncio
import html
import io
import math
from functools import partial
from pathlib import Path

import numpy as np
import panel as pn
from bokeh.models import BoxAnnotation, ColumnDataSource, CustomJSTickFormatter, Span
from bokeh.plotting import figure

from ..blocks import loops
from ..model.coefficients import TABLE1
from ..sim.signals import signal
from .export import python_snippet
from .failures import describe_settings
from .runs import METRIC_DISPLAY, Runner, format_metric
from .settings import FRICTION_MODELS, TunerSettings, coefficients, gain_sliders

__all__ = ["TunerPage"]

#: Signals the plots draw; a signal the loop lacks (d_hat without an observer) is NaN.
SIGNALS = ("x", "x_ref", "e", "P", "P_cmd", "u", "d", "d_hat")
SCALE = {"x": 1e3, "x_ref": 1e3, "e": 1e3, "P": 1e-3, "P_cmd": 1e-3, "u": 1.0, "d": 1.0,
         "d_hat": 1.0}
SAMPLE_PERIODS = {"continuous": 0.0, "1 ms": 1e-3, "2 ms": 2e-3, "5 ms": 5e-3,
                  "10 ms": 1e-2, "20 ms": 2e-2}
#: Sample periods of the drive's pressure controller in a sampled run (each divides every
#: period of SAMPLE_PERIODS).
INNER_PERIODS = {"continuous": 0.0, "1 ms": 1e-3, "0.5 ms": 5e-4}
#: The drive's number fields: setting -> (label, factor from SI to the field's unit, low,
#: high). The low ends are the blocks' bounds (P_supply, the flow and V0 > 0 are checked by
#: the settings; kp, ki >= 0); the high ends are what a bench drive plausibly has.
DRIVE_FIELDS = {
    "drive_supply": ("supply pressure P_supply [kPa, gauge]", 1e-3, 0.0, 1000.0),
    "drive_flow": ("valve nominal flow [l/min] (ISO 6358, 6 to 5 bar)", 60000.0, 0.0, 1e4),
    "drive_V0": ("chamber volume V0 at x = 0, tubing incl. [cm^3]", 1e6, 0.0, 1e4),
    "drive_kp": ("inner loop kp [1/s]", 1.0, 0.0, None),
    "drive_ki": ("inner loop ki [1/s^2]", 1.0, 0.0, None),
}
PRESSURE_TITLES = {False: "pressure P (limits dashed, identified band shaded)",
                   True: "pressure P in the drive's chamber and its command P_cmd (limits "
                         "dashed, identified band shaded)"}
DRIVE_NOTE = ("<small>The controller's pressure becomes the command P_cmd of an inner "
              "pressure loop (pmctl.pressure_controller, PI through the inverted valve "
              "flow) driving a proportional valve (ISO 6358 flow; default a Festo "
              "MPYE-5-1/8-HF, 700 l/min) into the muscle's chamber (default a DMSP-20 with "
              "1 m of tubing); the plant feels the chamber's pressure P. The inner loop's "
              "model is this valve and this chamber at 25 mm. The drive replaces the valve "
              "lag, which is off while the drive is on.</small>")
PRESET_LABELS = {"C": "C (Table 1, nominal)", "C1": "C1 = 0.9 C", "C2": "C2 = 1.1 C"}
#: Shown value of a log slider: 3 significant digits of 10**position, as Python rounds it.
LOG_FORMAT = ("const v = Number((10 ** tick).toPrecision(3));"
              "return (v >= 1e5 || v < 1e-3) ? v.toExponential() : String(v);")


def _round3(value):
    return float(f"{value:.3g}")


def _slider(name, start, end, step, value, **kwargs):
    return pn.widgets.FloatSlider(label=name, start=min(start, value), end=max(end, value),
                                  step=step, value=value, sizing_mode="stretch_width", **kwargs)


class TunerPage:
    """The tuner: controls, live plots, metrics, baseline and export, as one Panel layout.

    Parameters
    ----------
    settings : TunerSettings, optional
        Initial settings; default :class:`~pmctl.app.TunerSettings`'s.
    coefficient_files : list of str, optional
        Coefficient files offered besides C, C1 and C2.
    debounce : float, default 0.1
        Pause in slider moves after which a run starts [s].

    Notes
    -----
    ``layout`` is the Panel object to serve or display (the page displays itself in
    a notebook and ``panel.panel(page)`` gives the layout); ``settings`` are the
    settings last asked for, ``last_good`` and ``baseline`` the
    :class:`~pmctl.app.TunerRun` shown and pinned. The first run starts once the page
    is loaded; every change of a control asks for a new run.
    """

    def __panel__(self):
        return self.layout

    def _repr_mimebundle_(self, include=None, exclude=None):
        return self.layout._repr_mimebundle_(include, exclude)

    def __init__(self, settings=None, *, coefficient_files=(), debounce=0.1):
        self.settings = TunerSettings() if settings is None else settings
        self.coefficient_files = [str(p) for p in coefficient_files]
        self.baseline = None
        self.last_good = None
        self._doc = pn.state.curdoc
        try:
            self._loop = asyncio.get_running_loop()
        except RuntimeError:
            self._loop = None
        self._gain_widgets = {}
        self._make_controls()
        self._make_plots()
        self._make_outputs()
        self.layout = pn.Row(self.sidebar, self.main, sizing_mode="stretch_width")
        self.runner = Runner(self._from_worker, debounce=debounce)
        if self._doc is not None and self._doc.session_context is not None:
            pn.state.on_session_destroyed(lambda context: self.runner.close())
        self._update_export()
        pn.state.onload(self.request)

    # --- controls ------------------------------------------------------------------
    def _make_controls(self):
        s = self.settings
        files = {f"file {Path(p).name}": p for p in self.coefficient_files}
        sets = {label: key for key, label in PRESET_LABELS.items() if key in TABLE1} | files
        for value in (s.plant, s.model):
            if value not in sets.values():
                sets[f"file {Path(value).name}"] = value
        w = pn.widgets
        self.w = {
            "controller": w.Select(label="controller", options=list(loops.CONTROLLERS),
                                   value=s.controller),
            "plant": w.Select(label="muscle (plant) coefficients", options=sets, value=s.plant),
            "model": w.Select(label="controller's model coefficients", options=sets,
                              value=s.model),
            "mass": _slider("mass M [kg]", 0.5, 10.0, 0.1, s.mass),
            "friction": w.Select(label="friction model",
                                 options={v: k for k, v in FRICTION_MODELS.items()},
                                 value=s.friction),
            "coulomb": _slider("Coulomb level Fc [N]", 0.0, 50.0, 0.5, s.coulomb),
            "viscous": _slider("viscous Fv [N s/m]", 0.0, 200.0, 1.0, s.viscous),
            "offset": _slider("reference offset [mm]", 0.0, 100.0, 0.5, 1e3 * s.offset),
            "amplitude": _slider("reference amplitude [mm]", 0.0, 30.0, 0.5,
                                 1e3 * s.amplitude),
            "valve_tau": _slider("valve lag tau [ms] (0: none)", 0.0, 100.0, 1.0,
                                 1e3 * s.valve_tau),
            "Ts": w.Select(label="sample period Ts", options=SAMPLE_PERIODS | (
                {} if s.Ts in SAMPLE_PERIODS.values() else {f"{1e3 * s.Ts:g} ms": s.Ts}),
                value=s.Ts),
            "sensor_resolution": _slider("sensor resolution [um] (0: none)", 0.0, 100.0, 1.0,
                                         1e6 * s.sensor_resolution),
            "sensor_noise": _slider("sensor noise std [um]", 0.0, 100.0, 1.0,
                                    1e6 * s.sensor_noise),
            "T": _slider("simulated time T [s]", 1.0, 20.0, 1.0, s.T),
            "drive": w.Checkbox(label="pneumatic drive (valve flow, chamber, inner loop)",
                                value=s.drive),
            **{key: w.FloatInput(label=label, value=factor * getattr(s, key), start=low,
                                 end=high, format="0.[0000]", sizing_mode="stretch_width")
               for key, (label, factor, low, high) in DRIVE_FIELDS.items()},
            "drive_Ts": w.Select(label="inner loop sample period (sampled runs)",
                                 options=INNER_PERIODS | (
                                     {} if s.drive_Ts in INNER_PERIODS.values() else
                                     {f"{1e3 * s.drive_Ts:g} ms": s.drive_Ts}),
                                 value=s.drive_Ts),
        }
        for key, widget in self.w.items():
            if key != "controller":     # a new controller first gets its own gain sliders
                widget.param.watch(self._changed, "value")
        self.w["controller"].param.watch(self._controller_changed, "value")
        self.gains_box = pn.Column(sizing_mode="stretch_width")
        self._make_gain_sliders(keep=s.gains)
        self.drive_box = pn.Column(
            pn.pane.HTML(DRIVE_NOTE, margin=(0, 10)),
            *(self.w[key] for key in (*DRIVE_FIELDS, "drive_Ts")),
            sizing_mode="stretch_width")
        self._sensor_enable()
        reset = pn.widgets.Button(label="default gains", color="light")
        reset.on_click(lambda event: self._make_gain_sliders(keep={}, run=True))
        card = partial(pn.Card, sizing_mode="stretch_width", margin=(4, 0))
        self.sidebar = pn.Column(
            pn.pane.HTML("<h2 style='margin:0'>pmctl tuner</h2>"),
            card(self.w["controller"], self.w["model"], title="Controller"),
            card(self.gains_box, reset, title="Gains"),
            card(self.w["plant"], self.w["mass"], self.w["friction"], self.w["coulomb"],
                 self.w["viscous"], title="Plant and friction"),
            card(self.w["offset"], self.w["amplitude"], self.w["T"],
                 title="Reference (eq. 54) and run"),
            card(self.w["valve_tau"], self.w["drive"], self.drive_box, self.w["Ts"],
                 self.w["sensor_resolution"], self.w["sensor_noise"], title="Realistic rig",
                 collapsed=True),
            width=340)

    def _make_gain_sliders(self, keep, run=False):
        s = self.settings
        specs = gain_sliders(self.w["controller"].value, self._model_for_defaults(), M=s.mass)
        widgets, gains = {}, {}
        for spec in specs:
            value = float(keep.get(spec.key, spec.value))
            gains[spec.key] = value
            if spec.log:
                start, end = math.log10(spec.start), math.log10(spec.end)
                widget = _slider(spec.label, start, end, (end - start) / 400,
                                 math.log10(value), format=CustomJSTickFormatter(code=LOG_FORMAT))
            else:
                widget = _slider(spec.label, spec.start, spec.end,
                                 (spec.end - spec.start) / 200, value)
            widget.param.watch(partial(self._gain_moved, spec.key, spec.log), "value")
            widgets[spec.key] = widget
        self._gain_widgets, self.gains = widgets, gains
        notes = "<br>".join(f"<b>{html.escape(spec.key)}</b>: {html.escape(spec.what)}"
                            for spec in specs)
        self.gains_box.objects = [*widgets.values(),
                                  pn.pane.HTML(f"<small>{notes}</small>", margin=(0, 10))]
        if run:
            self._changed()

    def _model_for_defaults(self):
        try:
            return coefficients(self.w["model"].value)
        except (ValueError, OSError):
            return "C"

    def _gain_moved(self, key, log, event):
        self.gains[key] = _round3(10.0 ** event.new) if log else float(event.new)
        self._changed()

    def _controller_changed(self, event):
        self._make_gain_sliders(keep={}, run=True)

    def _sensor_enable(self):
        for key in ("sensor_resolution", "sensor_noise"):
            self.w[key].disabled = self.w["Ts"].value == 0
        drive = bool(self.w["drive"].value)
        self.w["valve_tau"].disabled = drive     # the drive and the valve lag exclude each other
        self.drive_box.visible = drive
        self.w["drive_Ts"].disabled = self.w["Ts"].value == 0

    def _drive_value(self, key):
        """A drive field in SI units; the setting as it was while the field still shows it."""
        factor = DRIVE_FIELDS[key][1]
        shown, before = self.w[key].value, getattr(self.settings, key)
        if shown is None:
            return math.nan      # an emptied field: refused by the settings' check
        return before if shown == factor * before else float(shown) / factor

    def read_settings(self):
        """The settings the controls show now (TunerSettings)."""
        w = {key: widget.value for key, widget in self.w.items()}
        sampled, drive = w["Ts"] > 0, bool(w["drive"])
        return TunerSettings(
            controller=w["controller"], plant=w["plant"], model=w["model"],
            mass=float(w["mass"]), friction=w["friction"], coulomb=float(w["coulomb"]),
            viscous=float(w["viscous"]), offset=w["offset"] / 1e3,
            amplitude=w["amplitude"] / 1e3, valve_tau=0.0 if drive else w["valve_tau"] / 1e3,
            Ts=float(w["Ts"]),
            sensor_resolution=w["sensor_resolution"] / 1e6 if sampled else 0.0,
            sensor_noise=w["sensor_noise"] / 1e6 if sampled else 0.0, T=float(w["T"]),
            drive=drive, **{key: self._drive_value(key) for key in DRIVE_FIELDS},
            drive_Ts=float(w["drive_Ts"]) if sampled and drive else 0.0,
            gains=dict(self.gains))

    def _changed(self, *events):
        self._sensor_enable()
        self.request()

    def request(self):
        """Read the controls and ask for a run of them."""
        self.settings = self.read_settings()
        self._update_export()
        number = self.runner.request(self.settings)
        self._status("running", number, f"run {number}: simulating ...")

    # --- plots ---------------------------------------------------------------------
    def _make_plots(self):
        empty = {"t": [], **{name: [] for name in SIGNALS}}
        self.source = ColumnDataSource(dict(empty), name="pmctl-current")
        self.base_source = ColumnDataSource(dict(empty), name="pmctl-baseline")
        options = {"height": 210, "sizing_mode": "stretch_width",
                   "tools": "pan,box_zoom,reset,save", "toolbar_location": "right"}
        x = figure(title="contraction x and reference x_ref", y_axis_label="mm", **options)
        options["x_range"] = x.x_range
        e = figure(title="tracking error e = x - x_ref", y_axis_label="mm", **options)
        p = figure(title=PRESSURE_TITLES[False], y_axis_label="kPa", **options)
        self.p_figure = p
        u = figure(title="spool command u of the drive's valve (full opening at +/-1)",
                   y_axis_label="u", y_range=(-1.1, 1.1), **(options | {"height": 150}))
        d = figure(title="disturbance d and estimate d_hat", y_axis_label="N",
                   x_axis_label="time [s]", **options)
        base = {"source": self.base_source, "color": "#999999", "line_dash": "dashed",
                "line_width": 1.5}
        self.base_renderers = [x.line("t", "x", legend_label="baseline x", **base),
                               e.line("t", "e", legend_label="baseline e", **base),
                               p.line("t", "P", legend_label="baseline P", **base),
                               d.line("t", "d_hat", legend_label="baseline d_hat", **base)]
        x.line("t", "x_ref", source=self.source, color="black", line_dash="dotted",
               legend_label="x_ref")
        x.line("t", "x", source=self.source, color="#1f77b4", line_width=2, legend_label="x")
        e.line("t", "e", source=self.source, color="#d62728", line_width=2, legend_label="e")
        self.p_cmd = p.line("t", "P_cmd", source=self.source, color="#ff7f0e",
                            legend_label="P_cmd (controller's, before valve or drive)")
        p.line("t", "P", source=self.source, color="#2ca02c", line_width=2,
               legend_label="P (at the muscle)")
        u.line("t", "u", source=self.source, color="#17becf", line_width=1.5, legend_label="u")
        d.line("t", "d", source=self.source, color="#9467bd", line_width=2, legend_label="d")
        self.d_hat = d.line("t", "d_hat", source=self.source, color="#8c564b",
                            legend_label="d_hat")
        self.limits = [Span(location=0.0, dimension="width", line_color="#d62728",
                            line_dash="dashed") for _ in range(2)]
        self.band = BoxAnnotation(bottom=150, top=420, fill_color="#2ca02c", fill_alpha=0.08)
        p.add_layout(self.band)
        for span in self.limits:
            p.add_layout(span)
        for fig in (x, e, p, u, d):
            fig.legend.location = "top_left"
            fig.legend.click_policy = "hide"
            fig.legend.label_text_font_size = "8pt"
        for renderer in self.base_renderers:
            renderer.visible = False
        self.figures = (x, e, p, u, d)
        panes = [pn.pane.Bokeh(f, sizing_mode="stretch_width") for f in self.figures]
        self.u_figure = u
        u.visible = False          # only a drive has a spool (the pane follows its figure)
        self.plots = pn.Column(*panes, sizing_mode="stretch_width")

    @staticmethod
    def _columns(resp):
        data = {"t": resp.time}
        for name in SIGNALS:
            try:
                data[name] = SCALE[name] * signal(resp, name)
            except ValueError:
                data[name] = np.full(resp.time.shape, np.nan)
        return data

    # --- outputs -------------------------------------------------------------------
    def _make_outputs(self):
        self.status = pn.pane.HTML(sizing_mode="stretch_width", margin=(0, 10))
        self.error = pn.pane.HTML("", sizing_mode="stretch_width", margin=(0, 10))
        self.notes = pn.pane.HTML("", sizing_mode="stretch_width", margin=(0, 10))
        self.table = pn.pane.HTML(self._table_html(), margin=(0, 10))
        pin = pn.widgets.Button(label="pin as baseline", color="primary")
        clear = pn.widgets.Button(label="clear baseline", color="light")
        pin.on_click(self._pin)
        clear.on_click(self._clear)
        self.snippet = pn.pane.HTML("", sizing_mode="stretch_width")
        self.json = pn.pane.HTML("", sizing_mode="stretch_width")
        downloads = pn.Row(
            pn.widgets.FileDownload(callback=lambda: io.StringIO(python_snippet(self.settings)),
                                    filename="pmctl_loop.py", label="download .py"),
            pn.widgets.FileDownload(callback=lambda: io.StringIO(self.settings.to_json()),
                                    filename="pmctl_tuner.json", label="download .json"))
        export = pn.Card(downloads, pn.Tabs(("Python", self.snippet), ("JSON", self.json)),
                         title="Export: the loop as Python, the settings as JSON",
                         sizing_mode="stretch_width")
        self.main = pn.Column(self.status, self.error, self.notes, self.plots,
                              pn.Row(self.table, pn.Column(pin, clear)), export,
                              sizing_mode="stretch_width")

    def _status(self, state, number, text):
        shown = 0 if self.last_good is None else self.last_good.number
        self.status.object = (f"<div id='pmctl-status' data-request='{number}' "
                              f"data-shown='{shown}' data-state='{state}'>"
                              f"{html.escape(text)}</div>")

    def _table_html(self):
        rows = []
        current = None if self.last_good is None else self.last_good.metrics
        base = None if self.baseline is None else self.baseline.metrics
        for key, (label, _, unit) in METRIC_DISPLAY.items():
            cells = [format_metric(key, m[key]) if m else "-" for m in (current, base)]
            rows.append(f"<tr data-key='{key}'><td>{label}</td><td>{unit}</td>"
                        f"<td class='current' style='text-align:right'>{cells[0]}</td>"
                        f"<td class='baseline' style='text-align:right'>{cells[1]}</td></tr>")
        return ("<table id='pmctl-metrics' style='border-collapse:collapse'><tr><th>metric"
                "</th><th>unit</th><th>current</th><th>baseline</th></tr>" + "".join(rows)
                + "</table>")

    def _update_export(self):
        try:
            code = python_snippet(self.settings)
        except ValueError as exc:
            code = f"# settings not valid: {exc}"
        self.snippet.object = f"<pre id='pmctl-snippet'>{html.escape(code)}</pre>"
        self.json.object = f"<pre id='pmctl-json'>{html.escape(self.settings.to_json())}</pre>"

    # --- results -------------------------------------------------------------------
    def _from_worker(self, run):
        """Hand a finished run from the worker thread to the page's own thread."""
        if self._doc is not None and self._doc.session_context is not None:
            self._doc.add_next_tick_callback(partial(self.show, run))
        elif self._loop is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self.show, run)
        else:
            self.show(run)

    def show(self, run):
        """Draw a finished :class:`~pmctl.app.TunerRun`; a failed one keeps the last plot.

        Parameters
        ----------
        run : TunerRun
            The run, from the page's runner.
        """
        newest = run.number >= self.runner.latest
        if run.ok:
            self.last_good = run
            self.source.data = self._columns(run.resp)
            self.p_cmd.visible = "P_cmd" in run.resp.output_labels
            self.d_hat.visible = "d_hat" in run.resp.output_labels
            self.u_figure.visible = "u" in run.resp.output_labels
            self.p_figure.title.text = PRESSURE_TITLES[run.settings.drive]
            for span, value in zip(self.limits, run.pressure_limits, strict=True):
                span.location = value / 1e3
            self.band.bottom, self.band.top = (b / 1e3 for b in run.band)
            self.error.object = ""
            self.table.object = self._table_html()
            self.notes.object = self._warnings_html(run.warnings)
            text = f"run {run.number} done in {run.seconds:.2f} s"
            state = "done"
        else:
            self.error.object = self._error_html(run)
            self.notes.object = self._warnings_html(run.warnings)
            text = f"run {run.number} failed after {run.seconds:.2f} s"
            state = "failed"
        if newest:
            self._status(state, run.number, text)

    def _error_html(self, run):
        if self.last_good is None:
            shown = "nothing to show yet"
        else:
            shown = (f"the plots show run {self.last_good.number}: "
                     f"{describe_settings(self.last_good.settings)}")
        way_out = run.way_out or "undo the last change"
        return ("<div id='pmctl-error' role='alert' style='color:#842029;background:#f8d7da;"
                "border:1px solid #f5c2c7;border-radius:4px;padding:6px 10px'>"
                f"<b>Run {run.number} failed</b>: <span class='cause'>"
                f"{html.escape(run.error)}</span><br><b>Way out</b>: <span class='way-out'>"
                f"{html.escape(way_out)}</span><br><small class='shown'>{html.escape(shown)}"
                "</small></div>")

    @staticmethod
    def _warnings_html(messages):
        if not messages:
            return ""
        items = "".join(f"<li>{html.escape(m)}</li>" for m in messages)
        return ("<div id='pmctl-warnings' role='status' style='color:#664d03;background:#fff3cd;"
                "border:1px solid #ffecb5;border-radius:4px;padding:4px 10px'><b>Warnings</b>"
                f"<ul style='margin:2px 0'>{items}</ul></div>")

    def _pin(self, event=None):
        if self.last_good is None:
            return
        self.baseline = self.last_good
        self.base_source.data = self._columns(self.baseline.resp)
        for renderer in self.base_renderers:
            renderer.visible = True
        self.table.object = self._table_html()

    def _clear(self, event=None):
        self.baseline = None
        for renderer in self.base_renderers:
            renderer.visible = False
        self.table.object = self._table_html()
