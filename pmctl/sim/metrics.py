"""Tracking and effort metrics of a simulated response."""

from __future__ import annotations

import numpy as np
from scipy.integrate import trapezoid

from ..blocks._limits import P_MAX_DEFAULT, P_MIN_DEFAULT, VALID_PRESSURE_RANGE
from .signals import signal

__all__ = ["METRIC_UNITS", "metrics"]

#: Unit of every entry that :func:`metrics` returns.
METRIC_UNITS = {
    "rms_error": "m",
    "max_abs_error": "m",
    "iae": "m s",
    "ise": "m^2 s",
    "mean_pressure": "Pa",
    "peak_pressure": "Pa",
    "time_at_pressure_limit": "s",
    "time_outside_model_range": "s",
}


def _time_where(t, mask):
    """Time [s] during which ``mask`` holds (along the last axis), each sample for its interval."""
    widths = np.zeros_like(t)
    widths[:-1] += np.diff(t) / 2
    widths[1:] += np.diff(t) / 2
    return np.sum(widths * mask, axis=-1)


def metric_arrays(t, e, P, *, P_min=P_MIN_DEFAULT, P_max=P_MAX_DEFAULT, limit_tol=1.0,
                  band=VALID_PRESSURE_RANGE):
    """The entries of :func:`metrics` from sampled error and pressure, along the last axis.

    Parameters
    ----------
    t : array
        Sample times [s], shape (n,).
    e, P : array
        Tracking error [m] and pressure [Pa], shape (..., n).
    P_min, P_max, limit_tol : float
        As for :func:`metrics` [Pa].
    band : tuple of float or None, default (150e3, 420e3)
        Pressure band [Pa] of the muscle's coefficients (None: unknown).

    Returns
    -------
    dict
        The keys of :data:`METRIC_UNITS`, each a float or an array of shape (...).
    """
    low, high = (-np.inf, np.inf) if band is None else band
    return {
        "rms_error": np.sqrt(np.mean(e**2, axis=-1)),
        "max_abs_error": np.max(np.abs(e), axis=-1),
        "iae": trapezoid(np.abs(e), t, axis=-1),
        "ise": trapezoid(e**2, t, axis=-1),
        "mean_pressure": np.mean(P, axis=-1),
        "peak_pressure": np.max(P, axis=-1),
        "time_at_pressure_limit": _time_where(t, (P <= P_min + limit_tol)
                                              | (P >= P_max - limit_tol)),
        "time_outside_model_range": _time_where(t, (P < low) | (P > high)),
    }


def window(t, t_from):
    """Mask of the samples from ``t_from`` [s] on; at least two samples must remain."""
    keep = t >= t_from - 1e-12
    if keep.sum() < 2:
        raise ValueError(
            f"t_from = {t_from!r} s leaves fewer than 2 samples; it must be below "
            f"{t[-2] if t.size > 1 else t[0]:g} s")
    return keep


def metrics(resp, t_from=0.0, *, P_min=P_MIN_DEFAULT, P_max=P_MAX_DEFAULT, limit_tol=1.0):
    """Tracking error and pressure statistics of a response, as a dict.

    Parameters
    ----------
    resp : control.TimeResponseData
        Response with outputs ``e`` [m] and ``P`` [Pa] (any loop of
        :func:`~pmctl.closed_loop`).
    t_from : float, default 0.0
        Start of the evaluation window [s]; e.g. 4.0 to skip the first
        period of eq. 54.
    P_min, P_max : float, default 0 and 600e3
        Pressure limits [Pa] of the controller, for ``time_at_pressure_limit``.
    limit_tol : float, default 1.0
        Distance from a limit [Pa] that still counts as at the limit.

    Returns
    -------
    dict
        ``rms_error`` [m] (root mean square of the samples), ``max_abs_error``
        [m], ``iae`` [m s] (integral of abs(e), trapezoidal), ``ise`` [m^2 s],
        ``mean_pressure`` and ``peak_pressure`` [Pa], ``time_at_pressure_limit``
        [s] and ``time_outside_model_range`` [s] (P outside the band the
        muscle's coefficients were identified over: the response's
        ``pressure_range`` from :func:`~pmctl.simulate`, else Table 1's
        150-420 kPa; 0 when the band is unknown). Units: :data:`METRIC_UNITS`.

    Examples
    --------
    >>> import numpy as np, control as ct
    >>> from pmctl import metrics
    >>> t = np.linspace(0.0, 1.0, 101)
    >>> resp = ct.TimeResponseData(t, np.vstack([np.full_like(t, 1e-3), np.full_like(t, 2e5)]),
    ...                            output_labels=["e", "P"], issiso=False)
    >>> m = metrics(resp)
    >>> round(m["rms_error"], 6), round(m["iae"], 6), m["time_at_pressure_limit"]
    (0.001, 0.001, 0.0)
    """
    t = np.asarray(resp.time, dtype=float)
    keep = window(t, t_from)
    values = metric_arrays(t[keep], signal(resp, "e")[keep], signal(resp, "P")[keep],
                           P_min=P_min, P_max=P_max, limit_tol=limit_tol,
                           band=getattr(resp, "pressure_range", VALID_PRESSURE_RANGE))
    return {k: float(v) for k, v in values.items()}
