"""A slider with a number field beside it: drag for a feel, type for an exact value.

:class:`SliderField` pairs a Panel ``FloatSlider`` (on a linear or a log scale) with a
``FloatInput`` that shows the same value in the same unit. A typed value within the
field's bound (the block's :class:`~pmctl.blocks._block.Bound`, in the field's unit) is
taken, widening the slider's range when it lies outside it; a value outside the bound is
refused: the field goes back to the value in use and a message under it names the valid
range (an element of class ``pmctl-refused`` with ``data-key`` the field's key).
"""

from __future__ import annotations

import html
import math

import panel as pn
from bokeh.models import CustomJSTickFormatter

from ..blocks._block import Bound

__all__ = ["LOG_FORMAT", "SliderField", "round3", "scaled_bound"]

#: Shown value of a log slider: 3 significant digits of 10**position, as Python rounds it.
LOG_FORMAT = ("const v = Number((10 ** tick).toPrecision(3));"
              "return (v >= 1e5 || v < 1e-3) ? v.toExponential() : String(v);")


def round3(value):
    """A value to 3 significant digits, as a log slider's position gives it.

    Parameters
    ----------
    value : float
        The value, in its unit.

    Returns
    -------
    float
        ``value`` rounded to 3 significant digits, in the same unit.

    Examples
    --------
    >>> from pmctl.app.fields import round3
    >>> round3(123456.0)
    123000.0
    """
    return float(f"{value:.3g}")


def scaled_bound(bound, factor, unit):
    """A block's bound with its ends multiplied by ``factor`` > 0, in ``unit``.

    Parameters
    ----------
    bound : pmctl.blocks._block.Bound
        The block's bound, in its SI unit.
    factor : float
        Factor from the SI unit to ``unit`` (1e3 for s to ms), > 0.
    unit : str
        The unit the page shows.

    Returns
    -------
    pmctl.blocks._block.Bound
        The same bound in ``unit``.

    Examples
    --------
    >>> from pmctl.blocks._block import Bound
    >>> from pmctl.app.fields import scaled_bound
    >>> scaled_bound(Bound("valve time constant", "s", lower=0.0), 1e3, "ms").describe()
    '>= 0 ms'
    """
    def scale(end):
        return None if end is None else factor * end

    return Bound(bound.what, unit, scale(bound.lower), scale(bound.upper), bound.lower_open,
                 bound.upper_open)


def _within(bound, value):
    if value is None or not math.isfinite(value):
        return False
    if bound.lower is not None and not (value > bound.lower if bound.lower_open
                                        else value >= bound.lower):
        return False
    return bound.upper is None or (value < bound.upper if bound.upper_open
                                   else value <= bound.upper)


class SliderField:
    """A slider and a number field for one value, refusing values outside its bound.

    Parameters
    ----------
    key : str
        What the value is called in messages and in ``data-key`` (a gain's
        ``"<block>.<gain>"``, a setting's name).
    label : str
        The slider's title, with the unit.
    start, end : float
        The slider's range, in the field's unit (widened to hold ``value``).
    value : float
        The initial value, in the field's unit.
    bound : Bound
        The valid range, in the field's unit.
    on_change : callable
        ``on_change(value)`` after every accepted change, from either widget.
    log : bool, default False
        Whether the slider moves on a log scale (its position is log10 of the value;
        a dragged value has 3 significant digits, a typed one is kept as typed).
    steps : int, default 200
        Number of slider steps over its range.

    Notes
    -----
    ``value`` is the value in use; ``layout`` the Panel object (slider and field in a
    row, the refusal message under them); ``refused`` the last refusal's text, or "".
    """

    def __init__(self, key, label, start, end, value, *, bound, on_change, log=False,
                 steps=200):
        self.key, self.bound, self.log, self._on_change = key, bound, log, on_change
        css = key.replace(".", "-")
        self.value, self.refused, self._quiet = float(value), "", False
        lo, hi = (min(start, value), max(end, value))
        if log:
            lo, hi = math.log10(lo), math.log10(hi)
            position = math.log10(value)
            extra = {"format": CustomJSTickFormatter(code=LOG_FORMAT)}
        else:
            position, extra = value, {}
        self.slider = pn.widgets.FloatSlider(label=label, start=lo, end=hi,
                                             step=(hi - lo) / steps, value=position,
                                             sizing_mode="stretch_width", **extra)
        self.input = pn.widgets.FloatInput(value=self.value, width=100, margin=(18, 5, 0, 0),
                                           css_classes=["pmctl-field", f"pmctl-field-{css}"])
        self.message = pn.pane.HTML("", margin=(0, 10))     # in the page while it says something
        self.slider.param.watch(self._slid, "value")
        self.input.param.watch(self._typed, "value")
        self.layout = pn.Column(pn.Row(self.slider, self.input, sizing_mode="stretch_width"),
                                sizing_mode="stretch_width", margin=0)

    @property
    def disabled(self):
        """Whether both widgets are disabled (bool)."""
        return self.slider.disabled

    @disabled.setter
    def disabled(self, value):
        self.slider.disabled = self.input.disabled = bool(value)

    def _slid(self, event):
        if self._quiet:
            return
        value = round3(10.0 ** event.new) if self.log else float(event.new)
        self._accept(value, move_slider=False)

    def _typed(self, event):
        if self._quiet:
            return
        value = None if event.new is None else float(event.new)
        if not _within(self.bound, value):
            shown = "an empty field" if value is None else f"{value:g}"
            self._refuse(f"{shown} refused: {self.key} ({self.bound.what}) must be "
                         f"{self.bound.describe()}; it stays {self.value:g}")
            return
        self._accept(value, move_slider=True)

    def _refuse(self, text):
        self.refused = text
        self.message.object = (f"<small class='pmctl-refused' data-key='{html.escape(self.key)}'"
                               f" role='alert' style='color:#842029'>{html.escape(text)}</small>")
        if self.message not in self.layout.objects:
            self.layout.append(self.message)
        self._set(self.input, self.value)

    def _accept(self, value, move_slider):
        self.value, self.refused = value, ""
        if self.message in self.layout.objects:
            self.layout.remove(self.message)
        if move_slider and self.log and value <= 0:
            pass                     # 0 has no place on a log scale: the slider stays
        elif move_slider:
            position = math.log10(value) if self.log else value
            self.slider.start = min(self.slider.start, position)
            self.slider.end = max(self.slider.end, position)
            self._set(self.slider, position)
        else:
            self._set(self.input, value)
        self._on_change(value)

    def _set(self, widget, value):
        self._quiet = True
        try:
            widget.value = value
        finally:
            self._quiet = False
