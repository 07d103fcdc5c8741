"""The tuner's plots: Bokeh figures of a run and of the pinned baseline.

:class:`TunerPlots` draws x against x_ref, the error, the pressure (with the
controller's limits and the identified band), a drive's spool command and the
disturbance with its estimate. Their data sources are named ``pmctl-current`` and
``pmctl-baseline`` (the browser tests read them), in the page's units (mm, kPa, N).
Each figure's legend sits above its traces, in a row, (named ``pmctl-legend-<signal>``:
x, e, P, u, d) and lists only the lines the run draws (no baseline before one is
pinned, no P_cmd or d_hat where the loop has none); a click on an entry hides its line.
The pressure axis (``pmctl-range-P``) always spans the controller's limits.
"""

from __future__ import annotations

import numpy as np
import panel as pn
from bokeh.models import BoxAnnotation, ColumnDataSource, Legend, Range1d, Span
from bokeh.plotting import figure

from ..sim.signals import signal

__all__ = ["PRESSURE_TITLES", "SCALE", "SIGNALS", "TunerPlots", "columns"]

#: Signals the plots draw; a signal the loop lacks (d_hat without an observer) is NaN.
SIGNALS = ("x", "x_ref", "e", "P", "P_cmd", "u", "d", "d_hat")
#: Factor from SI to the plots' unit (mm, kPa, N, u as it is).
SCALE = {"x": 1e3, "x_ref": 1e3, "e": 1e3, "P": 1e-3, "P_cmd": 1e-3, "u": 1.0, "d": 1.0,
         "d_hat": 1.0}
PRESSURE_TITLES = {False: "pressure P (limits dashed, identified band shaded)",
                   True: "pressure P in the drive's chamber and its command P_cmd (limits "
                         "dashed, identified band shaded)"}


def columns(resp):
    """A response's signals in the plots' units.

    Parameters
    ----------
    resp : control.TimeResponseData
        A run of the tuner's loop.

    Returns
    -------
    dict of numpy.ndarray
        ``t`` [s] and each of :data:`SIGNALS` scaled by :data:`SCALE` (mm, kPa, N, u as
        it is); NaN for a signal the loop lacks.
    """
    data = {"t": resp.time}
    for name in SIGNALS:
        try:
            data[name] = SCALE[name] * signal(resp, name)
        except ValueError:
            data[name] = np.full(resp.time.shape, np.nan)
    return data


class TunerPlots:
    """The figures of the current run and of the baseline.

    Notes
    -----
    ``layout`` is the Panel column of the figures; ``source`` and ``base_source`` the
    data of the run shown and of the baseline; ``p_cmd``, ``d_hat`` the renderers
    that only some loops have; ``u_figure`` the spool's figure (a drive only).
    """

    def __init__(self):
        empty = {"t": [], **{name: [] for name in SIGNALS}}
        self.source = ColumnDataSource(dict(empty), name="pmctl-current")
        self.base_source = ColumnDataSource(dict(empty), name="pmctl-baseline")
        options = {"height": 210, "sizing_mode": "stretch_width",
                   "tools": "pan,box_zoom,reset,save", "toolbar_location": "right"}
        x = figure(title="contraction x and reference x_ref", y_axis_label="mm", **options)
        options["x_range"] = x.x_range
        e = figure(title="tracking error e = x - x_ref", y_axis_label="mm", **options)
        self.p_range = Range1d(-30.0, 630.0, name="pmctl-range-P")
        p = figure(title=PRESSURE_TITLES[False], y_axis_label="kPa", y_range=self.p_range,
                   **options)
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
        self.figures = (x, e, p, u, d)
        self._items = {}
        for fig, name in zip(self.figures, ("x", "e", "P", "u", "d"), strict=True):
            inside = fig.legend[0]
            legend = Legend(items=list(inside.items), name=f"pmctl-legend-{name}",
                            click_policy="hide", label_text_font_size="8pt",
                            orientation="horizontal", location="top_left", margin=0,
                            padding=2, spacing=12, border_line_alpha=0)
            fig.center = [m for m in fig.center if not isinstance(m, Legend)]
            fig.add_layout(legend, "above")    # over the traces' area, never on the traces
            self._items[legend] = list(inside.items)
        self.drawn = {r: True for fig in self.figures for r in fig.renderers}
        for renderer in self.drawn:     # nothing selects or mutes a line: one glyph each
            renderer.nonselection_glyph = renderer.muted_glyph = None
        for renderer in self.base_renderers:
            renderer.visible = self.drawn[renderer] = False
        self._list_drawn()
        self.panes = [pn.pane.Bokeh(f, sizing_mode="stretch_width") for f in self.figures]
        self.u_figure = u
        u.visible = False          # only a drive has a spool: its pane joins the page then
        self.layout = pn.Column(*(pane for pane in self.panes if pane.object is not u),
                                sizing_mode="stretch_width")

    def _draw(self, renderer, drawn):
        self.drawn[renderer] = renderer.visible = bool(drawn)

    def _list_drawn(self):
        """Each legend lists the lines drawn (a line hidden by a click stays listed)."""
        for legend, items in self._items.items():
            legend.items = [item for item in items
                            if all(self.drawn.get(r, True) for r in item.renderers)]

    def show(self, run):
        """Draw a successful :class:`~pmctl.app.TunerRun`."""
        labels = run.resp.output_labels
        data = columns(run.resp)
        self.source.data = data
        self._draw(self.p_cmd, "P_cmd" in labels)
        self._draw(self.d_hat, "d_hat" in labels)
        self._spool("u" in labels)
        self.p_figure.title.text = PRESSURE_TITLES[run.settings.drive]
        for span, value in zip(self.limits, run.pressure_limits, strict=True):
            span.location = value / 1e3
        self.band.bottom, self.band.top = (b / 1e3 for b in run.band)
        self._pressure_range(data)
        self._list_drawn()

    def _spool(self, shown):
        """Show the spool's figure for a drive; out of the page (not sent) otherwise."""
        pane = self.panes[3]
        self.u_figure.visible = shown
        if shown and pane not in self.layout.objects:
            self.layout.insert(3, pane)

    def _pressure_range(self, data):
        """The pressure axis over the limits, the band and the run's pressures, 5 % more."""
        ends = [self.band.bottom, self.band.top]
        ends += [span.location for span in self.limits if np.isfinite(span.location)]
        for name in ("P", "P_cmd"):
            values = np.asarray(data[name], dtype=float)
            values = values[np.isfinite(values)]
            if values.size:
                ends += [float(values.min()), float(values.max())]
        if self.base_renderers[2].visible:
            values = np.asarray(self.base_source.data["P"], dtype=float)
            ends += [float(np.nanmin(values)), float(np.nanmax(values))]
        low, high = min(ends), max(ends)
        margin = 0.05 * (high - low) if high > low else 1.0
        self.p_range.start, self.p_range.end = low - margin, high + margin

    def pin(self, run):
        """Draw ``run`` as the baseline (dashed grey)."""
        self.base_source.data = columns(run.resp)
        for renderer in self.base_renderers:
            self._draw(renderer, True)
        self._list_drawn()

    def clear(self):
        """Hide the baseline."""
        for renderer in self.base_renderers:
            self._draw(renderer, False)
        self._list_drawn()
