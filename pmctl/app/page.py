"""The tuner's page: Panel widgets and Bokeh plots around :mod:`pmctl.app.runs`.

The page only reads its widgets into a :class:`~pmctl.app.TunerSettings`, hands
them to a :class:`~pmctl.app.Runner` and draws what comes back; every number it
shows comes from :func:`~pmctl.app.run_settings`. Elements the browser tests read
carry ids: ``pmctl-status`` (attributes ``data-request``, ``data-shown`` and
``data-state``: running, done or failed), ``pmctl-error``, ``pmctl-metrics`` (a row
per metric with ``data-key``, cells ``current`` and ``baseline``), ``pmctl-warnings``
(the run's warnings), ``pmctl-snippet`` and ``pmctl-json``; the plots' data sources are
named ``pmctl-current`` and ``pmctl-baseline``. Every slider has a number field beside it
(class ``pmctl-field-<key>``, the key's dots as dashes; :mod:`pmctl.app.fields`), whose
refusals carry the class ``pmctl-refused``; ``pmctl-shown`` and
``pmctl-baseline-settings`` give the settings of the run shown and of the baseline,
``pmctl-export`` what the export row last did (:mod:`pmctl.app.downloads`).
"""

from __future__ import annotations

import asyncio
import copy
import html
import math
from functools import partial
from pathlib import Path

import panel as pn

from ..blocks import loops
from ..blocks._block import Bound
from ..model.coefficients import TABLE1
from .downloads import ExportBar
from .export import python_snippet
from .failures import describe_settings
from .fields import SliderField, scaled_bound
from .plots import TunerPlots
from .runs import METRIC_DISPLAY, Runner, first_run, format_metric
from .settings import FRICTION_MODELS, SAME_AS_PLANT, TunerSettings, coefficients, gain_sliders

__all__ = ["TunerPage"]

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
DRIVE_NOTE = ("<small>The controller's pressure becomes the command P_cmd of an inner "
              "pressure loop (pmctl.pressure_controller, PI through the inverted valve "
              "flow) driving a proportional valve (ISO 6358 flow; default a Festo "
              "MPYE-5-1/8-HF, 700 l/min) into the muscle's chamber (default a DMSP-20 with "
              "1 m of tubing); the plant feels the chamber's pressure P. The inner loop's "
              "model is this valve and this chamber at 25 mm. The drive replaces the valve "
              "lag, which is off while the drive is on.</small>")
PRESET_LABELS = {"C": "C (Table 1, nominal)", "C1": "C1 = 0.9 C", "C2": "C2 = 1.1 C"}
#: The number sliders of the page: setting -> (label, factor from SI to the field's unit,
#: slider start, slider end, the valid range in SI units). Bounds are the blocks' where a
#: block has one (the plant's and controller's M > 0, friction levels >= 0), else the
#: settings' (T > 0 s, the rest >= 0; 0 switches a valve lag or a sensor off).
NUMBER_FIELDS = {
    "mass": ("mass M of the plant [kg]", 1.0, 0.5, 10.0, Bound("mass M", "kg", 0.0, None, True)),
    "coulomb": ("Coulomb level Fc [N]", 1.0, 0.0, 50.0, Bound("Coulomb friction", "N", 0.0)),
    "viscous": ("viscous Fv [N s/m]", 1.0, 0.0, 200.0,
                Bound("viscous friction coefficient", "N s/m", 0.0)),
    "offset": ("reference offset [mm]", 1e3, 0.0, 100.0, Bound("sine offset", "m", 0.0)),
    "amplitude": ("reference amplitude [mm]", 1e3, 0.0, 30.0,
                  Bound("sine amplitude", "m", 0.0)),
    "T": ("simulated time T [s]", 1.0, 1.0, 20.0,
          Bound("simulated time T", "s", 0.0, 600.0, True)),
    "valve_tau": ("valve lag tau [ms] (0: none)", 1e3, 0.0, 100.0,
                  Bound("valve time constant tau", "s", 0.0)),
    "sensor_resolution": ("sensor resolution [um] (0: none)", 1e6, 0.0, 100.0,
                          Bound("sensor resolution", "m", 0.0)),
    "sensor_noise": ("sensor noise std [um]", 1e6, 0.0, 100.0,
                     Bound("sensor noise standard deviation", "m", 0.0)),
    "model_mass": ("controller's model mass M [kg]", 1.0, 0.5, 10.0,
                   Bound("controller's mass M", "kg", 0.0, None, True)),
}
_UNITS = {"mass": "kg", "coulomb": "N", "viscous": "N s/m", "offset": "mm", "amplitude": "mm",
          "T": "s", "valve_tau": "ms", "sensor_resolution": "um", "sensor_noise": "um",
          "model_mass": "kg"}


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
    attach : bool, default True
        Bind the page to the current document now (see ``attach()``).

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

    def __init__(self, settings=None, *, coefficient_files=(), debounce=0.1, attach=True):
        self.settings = TunerSettings() if settings is None else settings
        self.coefficient_files = [str(p) for p in coefficient_files]
        self.baseline = None
        self.last_good = None
        self._doc = self._loop = None
        self._gain_widgets = {}
        self._make_controls()
        self.plots = TunerPlots()
        self._make_outputs()
        self.layout = pn.Row(self.sidebar, self.main, sizing_mode="stretch_width")
        self.runner = Runner(self._from_worker, debounce=debounce)
        self._update_export()
        if attach:
            self.attach()

    def attach(self):
        """Bind the page to the document being built: a server session's or a notebook's.

        A page made with ``attach=False`` (ahead of a session, as ``pmctl app`` keeps one
        spare) is bound here, in the session that shows it. In a server session the run
        of the initial settings is shown at once; elsewhere it starts when the page loads.
        """
        self._doc = pn.state.curdoc
        try:
            self._loop = asyncio.get_running_loop()
        except RuntimeError:
            self._loop = None
        if self._doc is not None and self._doc.session_context is not None:
            pn.state.on_session_destroyed(lambda context: self.runner.close())
            self._first_answer()     # in the document the browser first receives
        else:
            pn.state.onload(self.request)

    def _first_answer(self):
        """Show the run of the initial settings at once (cached across sessions)."""
        self.settings = self.read_settings()
        number = self.runner.take()
        run = copy.copy(first_run(self.settings))
        run.number = number
        self.show(run)

    # --- controls ------------------------------------------------------------------
    def _make_controls(self):
        s = self.settings
        files = {f"file {Path(p).name}": p for p in self.coefficient_files}
        sets = {label: key for key, label in PRESET_LABELS.items() if key in TABLE1} | files
        for value in (s.plant, s.model):
            if value not in sets.values() and value != SAME_AS_PLANT:
                sets[f"file {Path(value).name}"] = value
        w = pn.widgets
        self.w = {
            "controller": w.Select(label="controller", options=list(loops.CONTROLLERS),
                                   value=s.controller),
            "plant": w.Select(label="muscle (plant) coefficients", options=sets, value=s.plant),
            "model": w.Select(label="controller's model coefficients",
                              options={"same as plant": SAME_AS_PLANT} | sets, value=s.model),
            "same_mass": w.Checkbox(label="controller's model mass same as plant",
                                    value=s.model_mass is None),
            "friction": w.Select(label="friction model",
                                 options={v: k for k, v in FRICTION_MODELS.items()},
                                 value=s.friction),
            "Ts": w.Select(label="sample period Ts", options=SAMPLE_PERIODS | (
                {} if s.Ts in SAMPLE_PERIODS.values() else {f"{1e3 * s.Ts:g} ms": s.Ts}),
                value=s.Ts),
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
        self.f = {}
        for key, (label, factor, start, end, bound) in NUMBER_FIELDS.items():
            value = s.controller_mass if key == "model_mass" else getattr(s, key)
            self.f[key] = SliderField(key, label, start, end, factor * value,
                                      bound=scaled_bound(bound, factor, _UNITS[key]),
                                      on_change=self._changed)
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
        f = {key: field.layout for key, field in self.f.items()}
        self.sidebar = pn.Column(
            pn.pane.HTML("<h2 style='margin:0'>pmctl tuner</h2>"),
            card(self.w["controller"], self.w["model"], self.w["same_mass"], f["model_mass"],
                 title="Controller and its model"),
            card(self.gains_box, reset, title="Gains"),
            card(self.w["plant"], f["mass"], self.w["friction"], f["coulomb"], f["viscous"],
                 title="Plant and friction"),
            card(f["offset"], f["amplitude"], f["T"], title="Reference (eq. 54) and run"),
            self._rig_card(card, f), width=360)

    def _rig_card(self, card, f):
        """The rig's card; its controls reach the browser once it is opened (or needed)."""
        objects = [f["valve_tau"], self.w["drive"], self.drive_box, self.w["Ts"],
                   f["sensor_resolution"], f["sensor_noise"]]
        s = self.settings
        needed = s.valve_tau > 0 or s.drive or s.sampled
        rig = card(*(objects if needed else []), title="Realistic rig", collapsed=not needed)

        def opened(event):
            if not event.new and not rig.objects:
                rig.objects = objects
        rig.param.watch(opened, "collapsed")
        return rig

    def _make_gain_sliders(self, keep, run=False):
        s = self.settings
        specs = gain_sliders(self.w["controller"].value, self._model_for_defaults(),
                             M=s.controller_mass)
        fields, gains = {}, {}
        for spec in specs:
            value = float(keep.get(spec.key, spec.value))
            gains[spec.key] = value
            fields[spec.key] = SliderField(
                spec.key, spec.label, spec.start, spec.end, value, bound=spec.bound,
                log=spec.log and value > 0, steps=400 if spec.log else 200,
                on_change=partial(self._gain_set, spec.key))
        self._gain_widgets = {key: field.slider for key, field in fields.items()}
        self.gain_fields, self.gains = fields, gains
        notes = "<br>".join(f"<b>{html.escape(spec.key)}</b>: {html.escape(spec.what)}, "
                            f"{html.escape(spec.bound.describe())}" for spec in specs)
        self.gains_box.objects = [*(field.layout for field in fields.values()),
                                  pn.pane.HTML(f"<small>{notes}</small>", margin=(0, 10))]
        if run:
            self._changed()

    def _model_for_defaults(self):
        try:
            return coefficients(self.read_model())
        except (ValueError, OSError):
            return "C"

    def read_model(self):
        """The controller's coefficient set the controls show: the plant's for "same" (str)."""
        model = self.w["model"].value
        return self.w["plant"].value if model == SAME_AS_PLANT else model

    def _gain_set(self, key, value):
        self.gains[key] = float(value)
        self._changed()

    def _controller_changed(self, event):
        self._make_gain_sliders(keep={}, run=True)

    def _sensor_enable(self):
        for key in ("sensor_resolution", "sensor_noise"):
            self.f[key].disabled = self.w["Ts"].value == 0
        drive = bool(self.w["drive"].value)
        self.f["valve_tau"].disabled = drive     # the drive and the valve lag exclude each other
        self.drive_box.visible = drive
        self.w["drive_Ts"].disabled = self.w["Ts"].value == 0
        self.f["model_mass"].disabled = bool(self.w["same_mass"].value)

    def _drive_value(self, key):
        """A drive field in SI units; the setting as it was while the field still shows it."""
        factor = DRIVE_FIELDS[key][1]
        shown, before = self.w[key].value, getattr(self.settings, key)
        if shown is None:
            return math.nan      # an emptied field: refused by the settings' check
        return before if shown == factor * before else float(shown) / factor

    def _number(self, key):
        """A number field's value in SI units; the setting itself while the field shows it."""
        factor = NUMBER_FIELDS[key][1]
        shown = self.f[key].value
        before = (self.settings.controller_mass if key == "model_mass"
                  else getattr(self.settings, key))
        return before if shown == factor * before else float(shown) / factor

    def read_settings(self):
        """The settings the controls show now (TunerSettings)."""
        w = {key: widget.value for key, widget in self.w.items()}
        n = {key: self._number(key) for key in NUMBER_FIELDS}
        sampled, drive = w["Ts"] > 0, bool(w["drive"])
        return TunerSettings(
            controller=w["controller"], plant=w["plant"], model=w["model"],
            mass=n["mass"], model_mass=None if w["same_mass"] else n["model_mass"],
            friction=w["friction"], coulomb=n["coulomb"], viscous=n["viscous"],
            offset=n["offset"], amplitude=n["amplitude"],
            valve_tau=0.0 if drive else n["valve_tau"], Ts=float(w["Ts"]),
            sensor_resolution=n["sensor_resolution"] if sampled else 0.0,
            sensor_noise=n["sensor_noise"] if sampled else 0.0, T=n["T"],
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
        self.export_bar = ExportBar(lambda: self.settings)
        export = pn.Card(pn.Tabs(("Python", self.snippet), ("JSON", self.json)),
                         title="The loop as Python, the settings as JSON",
                         sizing_mode="stretch_width")
        self.shown = pn.pane.HTML("", sizing_mode="stretch_width", margin=(0, 10))
        self.base_info = pn.pane.HTML(self._baseline_html(), sizing_mode="stretch_width",
                                      margin=(0, 10))
        self.main = pn.Column(self.status, self.export_bar.layout, self.error, self.notes,
                              pn.Row(self.table, pn.Column(pin, clear, self.base_info,
                                                           sizing_mode="stretch_width"),
                                     sizing_mode="stretch_width"),
                              self.shown, self.plots.layout, export,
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
        heads = "".join(f"<th style='text-align:{align}'>{name}</th>" for name, align in (
            ("metric", "left"), ("unit", "left"), ("current", "right"), ("baseline", "right")))
        return ("<style>#pmctl-metrics td, #pmctl-metrics th {padding:1px 10px 1px 0;"
                "border-bottom:1px solid #eee;font-size:90%}</style>"
                "<table id='pmctl-metrics' style='border-collapse:collapse'>"
                f"<tr>{heads}</tr>" + "".join(rows) + "</table>")

    def _baseline_html(self):
        if self.baseline is None:
            text = "no baseline pinned: 'pin as baseline' keeps the run shown, dashed grey"
        else:
            text = (f"baseline: run {self.baseline.number}, "
                    f"{describe_settings(self.baseline.settings)}")
        return f"<small id='pmctl-baseline-settings'>{html.escape(text)}</small>"

    def _update_export(self):
        try:
            code = python_snippet(self.settings)
        except ValueError as exc:
            code = f"# settings not valid: {exc}"
        self.snippet.object = f"<pre id='pmctl-snippet'>{html.escape(code)}</pre>"
        self.json.object = f"<pre id='pmctl-json'>{html.escape(self.settings.to_json())}</pre>"
        self.export_bar.enable(self.settings)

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
            self.plots.show(run)
            self.shown.object = (f"<small id='pmctl-shown'>the plots show run {run.number}: "
                                 f"{html.escape(describe_settings(run.settings))}</small>")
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
        self.plots.pin(self.baseline)
        self.base_info.object = self._baseline_html()
        self.table.object = self._table_html()

    def _clear(self, event=None):
        self.baseline = None
        self.plots.clear()
        self.base_info.object = self._baseline_html()
        self.table.object = self._table_html()
