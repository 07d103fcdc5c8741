r"""Identify the pneumatic drive: the valve's flow, its spool's lag and the chamber's volume.

:func:`~pmctl.proportional_valve` and :func:`~pmctl.muscle_chamber` need the valve's sonic
conductance C [m^3/(s Pa)] and critical pressure ratio b (ISO 6358), its spool's time
constant tau [s], and the chamber's volume V0 [m^3] at zero contraction (the tubing's dead
volume included). A datasheet gives a nominal flow, rarely b, and never the volume of the
tubing. :func:`fit_pneumatics` fits them to what a rig records anyway: the muscle's pressure
while it is **held at a fixed length** and the valve is driven by **known spool commands**,
steps that fill it from the supply and vent it to the exhaust.

The model
---------
With the muscle held (v = 0) at contraction x, the spool s follows the command u (held from
one sample to the next, as a digital controller writes it) with the first-order lag of the
valve block, and the gauge pressure follows the valve's flow into the fixed volume:

.. math::

    s(t) = u_k + (s(t_k) - u_k)\,e^{-(t - t_k)/\tau} \quad (t_k \le t < t_{k+1}), \qquad
    \dot P = \frac{n R T}{V}\,\dot m(s, P; C, b), \qquad
    V = V_0 + V_1 x + V_2 x^2 + V_{added}

with :math:`\dot m` the valve's flow (:func:`~pmctl.model.valve_mass_flow`) and
:math:`\dot P` the chamber's law (:func:`~pmctl.model.chamber_pressure_rate`), both from
:mod:`pmctl.model.pneumatics`, the equations the blocks integrate. The spool's lag is
solved in closed form between command changes (so that no tau, however short, makes the
integration stiff); the pressure is integrated by :func:`scipy.integrate.solve_ivp`
(LSODA) from one command change to the next. Each record starts with the spool at its
first command (settled) and at a fitted initial pressure. The least squares (scipy's
``least_squares``, trust-region reflective within the physical bounds) weighs each
record's residual by its pressure noise, estimated from the record's fourth differences,
and its Jacobian comes from copies of the model with each parameter moved, integrated as
one stacked state (same steps, smooth differences).

What the records identify
-------------------------
* **C / V**: the choked flow is C rho0 p_up sqrt(T0 / T), so a fill's or a vent's initial
  ramp gives n R T C rho0 p_up sqrt(T0 / T) / V (the drive's closed-form test). At one
  volume the pressure depends on C and V0 only through C / V: records at **one volume
  cannot separate C from V0**. Hold the muscle at two or more lengths (the volume grows
  by V1 x + V2 x^2, some 15-20 % of a 20 mm muscle's over its stroke), or, better,
  connect a **known volume** (a small calibrated tank, ``added_volume=``) for some of the
  records; or fix C (a datasheet's) or V0. The polytropic exponent n is held fixed (the
  chamber's, 1.2 by default): a wrong n leaves V0 exact and scales the fitted C by
  n_true / n.
* **b**: the flow depends on b only where it is subsonic, at pressure ratios above b
  (fill: muscle over supply, vent: atmosphere over muscle, absolute): fills that run up to
  near the supply pressure and vents that run down to near atmosphere show it; steps that
  stay choked do not.
* **tau**: the spool's lag delays each step's ramp by about tau; a large opening (a fast
  ramp) shows it against C, a small one (a slow ramp) shows C without it.

:func:`pneumatic_steps` designs such a command: fill and vent steps at a large and a small
opening. :func:`~pmctl.identify.synthetic_pneumatic_record` produces what a rig would record
from a known drive.
"""

from __future__ import annotations

import datetime as _dt
import inspect
import json
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
from matplotlib.figure import Figure
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from ..blocks.chamber import muscle_chamber
from ..blocks.proportional_valve import proportional_valve
from ..model.files import json_ready
from ..model.pneumatics import (
    chamber_pressure_rate,
    chamber_volume,
    valve_mass_flow,
)
from . import data as _data
from ._stats import (
    CORRELATION_LIMIT,
    FIT_TOLERANCE,
    Estimates,
    FitWarning,
    IdentifiabilityWarning,
    estimates,
    white_noise_level,
)
from .data import QUANTITIES, read_table
from .provenance import estimates_record, source_entry

__all__ = [
    "COMMAND_UNITS",
    "HELD_SPREAD",
    "PNEUMATIC_FILE_FORMAT",
    "PNEUMATIC_FREE",
    "PNEUMATIC_NOISE_FLOOR",
    "PNEUMATIC_UNITS",
    "VOLUME_CONTRAST",
    "PneumaticFit",
    "fit_pneumatics",
    "load_pneumatics",
    "pneumatic_steps",
    "read_pneumatic_record",
]

#: The coefficients :func:`fit_pneumatics` can fit (all of them by default): the valve's
#: sonic conductance C, critical pressure ratio b and spool time constant tau, and the
#: chamber's volume V0 at zero contraction.
PNEUMATIC_FREE = ("C", "b", "V0", "tau")

#: SI unit of each parameter of the valve and the chamber ("" for a ratio or an exponent).
PNEUMATIC_UNITS = MappingProxyType({
    "C": "m^3/(s Pa)", "b": "", "tau": "s", "P_supply": "Pa", "P_atm": "Pa", "T_supply": "K",
    "r_lam": "", "V0": "m^3", "V1": "m^2", "V2": "m", "n": "", "T": "K",
})

#: Units the spool command column may be recorded in, as factors to the opening -1 to 1.
COMMAND_UNITS = MappingProxyType({"1": 1.0, "%": 0.01})

#: ``(format, version)`` of the file ``PneumaticFit.save()`` writes.
PNEUMATIC_FILE_FORMAT = ("pmctl.pneumatics", 1)

#: Least relative difference between the records' volumes (at the start V0) for C and V0 to
#: be fitted together: below it the records see one volume, and only C / V.
VOLUME_CONTRAST = 0.01

#: Largest spread [m] of a record's contraction column for the muscle to count as held.
HELD_SPREAD = 0.5e-3

#: Least pressure noise [Pa] a fit is judged against (a 16-bit reading of a 1 MPa sensor
#: resolves 15 Pa), so that a noise-free record is not flagged for the integrator's error.
PNEUMATIC_NOISE_FLOOR = 1.0

#: Pressure scale [Pa] of the integrator's absolute tolerance (rtol times this).
_P_SCALE = 1e5

#: Relative step of the finite differences of the Jacobian, in the solver's scaled variables.
_FD_STEP = 1e-7

#: The valve's and the chamber's parameters, as the blocks name them.
_VALVE_KEYS = ("C", "b", "tau", "P_supply", "P_atm", "T_supply", "r_lam")
_CHAMBER_KEYS = ("V0", "V1", "V2", "n", "T", "P_atm")

#: What each coefficient is, for messages.
_WHAT = {"C": "sonic conductance C", "b": "critical pressure ratio b",
         "V0": "chamber volume V0", "tau": "spool time constant tau"}


def _defaults(factory, keys, given):
    signature = inspect.signature(factory).parameters
    values = {k: given.get(k, signature[k].default) for k in keys}
    return {k: float(v) for k, v in values.items()}


def _block_parameters(given, what, factory, keys, law):
    """The parameters of a valve or a chamber: defaults, a mapping's or a block's."""
    if given is None:
        given = {}
    elif hasattr(given, "pmctl_block") and hasattr(given, "params"):
        info = given.pmctl_block
        if info.options.get("law") != law:
            raise ValueError(f"{what} must be a {factory.__name__} block or a mapping of its "
                             f"parameters ({', '.join(keys)}), got the block {info.name!r}")
        given = info.local(given.params)
    elif not isinstance(given, Mapping):
        raise ValueError(f"{what} must be a mapping of {factory.__name__}'s parameters "
                         f"({', '.join(keys)}) or such a block, got {type(given).__name__}")
    unknown = [k for k in given if k not in keys]
    if unknown:
        raise ValueError(f"{what} has unknown parameter {unknown[0]!r}; its parameters are "
                         f"{', '.join(keys)}")
    values = _defaults(factory, keys, dict(given))
    factory(**values)                      # the block's own checks: ranges, b < r_lam
    return values


def pneumatic_steps(openings=(1.0, 0.2), *, dt=1e-3, rest=0.02, fill=None, vent=None,
                    valve=None, chamber=None, x=0.0):
    """A spool command for :func:`fit_pneumatics`: fill and vent steps at several openings.

    From the valve closed (``rest`` seconds), for each opening a in ``openings``: u = +a
    (fill from the supply) for ``fill / a`` seconds, then u = -a (vent to the exhaust) for
    ``vent / a`` seconds. The flow is proportional to the opening, so each step takes as
    long at every opening to fill the muscle up to near the supply pressure and to vent it
    to near atmosphere: both the choked and the subsonic flow are seen each way, the large
    opening's fast ramp shows the spool's lag and the small one's slow ramp the flow
    without it.

    Parameters
    ----------
    openings : tuple of float, default (1.0, 0.2)
        Openings a, 0 < a <= 1 (the spool command's magnitude).
    dt : float, default 1e-3
        Sample interval [s] of the command (the record's; 1 kHz by default).
    rest : float, default 0.02
        The valve closed at the start [s], at least a few spool time constants.
    fill, vent : float, optional
        Step durations [s] at full opening. Default: 2.5 and 3.5 times the time the
        nominal drive's initial choked ramp at full opening takes to reach the supply
        pressure (``valve`` and ``chamber`` at ``x``; about 59 and 83 ms for the default
        drive), which brings the pressure to within a few kPa of the supply and of
        atmosphere.
    valve, chamber : mapping or NonlinearIOSystem, optional
        The nominal drive the default durations are computed for (as for
        :func:`fit_pneumatics`); default the blocks' defaults.
    x : float, default 0.0
        Contraction [m] the nominal chamber is held at.

    Returns
    -------
    dict
        ``t`` [s] (from 0, every ``dt``) and ``u`` (spool command, held from each sample to
        the next): a record's command columns.

    Examples
    --------
    >>> from pmctl.identify import pneumatic_steps
    >>> steps = pneumatic_steps((1.0, 0.2))
    >>> sorted(set(steps["u"].tolist()))
    [-1.0, -0.2, 0.0, 0.2, 1.0]
    >>> steps["t"].size                          # 0.873 s at 1 kHz
    873
    """
    openings = [float(a) for a in np.atleast_1d(openings)]
    if not openings or not all(0.0 < a <= 1.0 for a in openings):
        raise ValueError(f"openings must be spool openings 0 < a <= 1, got {openings!r}")
    for name, value in (("dt", dt), ("rest", rest)):
        if not (math.isfinite(value) and value >= (0.0 if name == "rest" else 1e-9)):
            raise ValueError(f"{name} must be a time {'>= 0' if name == 'rest' else '> 0'} s, "
                             f"got {value!r}")
    if fill is None or vent is None:
        v = _block_parameters(valve, "valve", proportional_valve, _VALVE_KEYS,
                              "proportional_valve")
        c = _block_parameters(chamber, "chamber", muscle_chamber, _CHAMBER_KEYS,
                              "muscle_chamber")
        rate = chamber_pressure_rate(
            0.0, valve_mass_flow(1.0, 0.0, v["C"], v["b"], v["P_supply"], v["P_atm"],
                                 v["T_supply"], r_lam=v["r_lam"]),
            float(x), 0.0, c["V0"], c["V1"], c["V2"], c["n"], c["T"], c["P_atm"])
        ramp = v["P_supply"] / float(rate)
        fill = 2.5 * ramp if fill is None else fill
        vent = 3.5 * ramp if vent is None else vent
    for name, value in (("fill", fill), ("vent", vent)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be a duration > 0 s, got {value!r}")
    levels, durations = [0.0], [float(rest)]
    for a in openings:
        levels += [a, -a]
        durations += [fill / a, vent / a]
    counts = [max(round(d / dt), 1) for d in durations]
    u = np.repeat(levels, counts)
    return {"t": np.arange(u.size) * float(dt), "u": u}


# -- reading -------------------------------------------------------------------------------


def _command_column(data, name, unit, options, where):
    """The spool command column ``name`` of ``data`` as openings, checked (-1 to 1)."""
    table = _data._table_of(data, options)
    if name not in table.columns:
        listed = ", ".join(map(repr, table.header)) or "none"
        place = (f"its header (line {table.header_line}) has {listed}" if table.is_file
                 else f"columns are {listed}")
        raise ValueError(f"missing column {name!r} (spool command) in the {table.source}; "
                         f"{place}: name the column with columns={{'u': '<a column of the "
                         "header>'}}")
    decimal = _data._file_decimal(table, [name]) if table.is_file else None
    values = _data._as_floats(table, name, decimal) * COMMAND_UNITS[unit]
    bad = ~np.isfinite(values) | (np.abs(values) > 1.0 + 1e-12)
    if bad.any():
        i = int(np.argmax(bad))
        hint = ("" if not np.isfinite(values[i]) else
                "; recorded in per cent? pass units={'u': '%'}" if unit == "1" and
                abs(values[i]) <= 100.0 else "; a voltage? convert it to the opening first, "
                "e.g. u = (U - 5 V) / 5 V for a valve centred at 5 V")
        raise ValueError(f"{where(i)}: spool command column {name!r} must be a finite "
                         f"opening within -1 to 1 (positive fills from the supply, negative "
                         f"vents) after conversion from {unit!r}, got "
                         f"{_shown(table.columns[name][i])}{hint}")
    return np.clip(values, -1.0, 1.0)


def _shown(cell):
    """A recorded value as written: a file's text quoted, a number as a plain number."""
    return repr(cell) if isinstance(cell, str) else f"{float(cell):g}"


def read_pneumatic_record(data, *, columns=None, units=None, x=None, P_offset=None, sep=None,
                          decimal=None, comment=None, encoding=None, skiprows=None):
    """Read one pressure record of the drive: time, gauge pressure, spool command (, length).

    Parameters
    ----------
    data : pandas.DataFrame, mapping or str
        Columns ``t`` [s], ``P`` [Pa, gauge], ``u`` (spool command, -1 to 1: positive
        connects the supply, negative the exhaust) and, unless ``x`` is given, ``x`` [m]
        (the held contraction); a CSV path as :func:`~pmctl.identify.data.read_table` reads it.
    columns : mapping, optional
        Column name per quantity (``t``, ``P``, ``u``, ``x``) when not its own.
    units : mapping, optional
        Units as for :func:`~pmctl.identify.read_measurements` (``t``: s, ms; ``P``: Pa,
        kPa, MPa, bar, psi; ``x``: m, mm, um), and ``u``: ``"1"`` (an opening, default) or
        ``"%"``.
    x : float, optional
        The held contraction [m]; default the record's ``x`` column's mean, which must
        stay within :data:`HELD_SPREAD` (0.5 mm).
    P_offset : float or "auto", optional
        The pressure sensor's reading at zero gauge pressure [Pa], subtracted.
    sep, decimal, comment, encoding, skiprows : optional
        How a file is read; see :func:`~pmctl.identify.data.read_table`.

    Returns
    -------
    dict
        ``t`` [s], ``P`` [Pa], ``u``, ``x`` [m] (a float), ``lines`` (the file line or
        table row of each sample) and ``source``.

    Raises
    ------
    ValueError
        As :func:`~pmctl.identify.data.read_table` raises (the file and line named), for a
        missing ``u`` column, a command outside -1 to 1 (naming the line; per cent or a
        voltage suspected), or a contraction column that is not held.

    Examples
    --------
    >>> from pmctl.identify import read_pneumatic_record
    >>> rec = read_pneumatic_record({"t": [0, 1, 2], "P": [0, 50, 90], "u": [0, 20, 20]},
    ...                             units={"t": "ms", "P": "kPa", "u": "%"}, x=0.0)
    >>> rec["u"].tolist(), rec["P"].tolist()
    ([0.0, 0.2, 0.2], [0.0, 50000.0, 90000.0])
    """
    columns, units = dict(columns or {}), dict(units or {})
    valid = (*QUANTITIES, "u")
    for mapping, what in ((columns, "columns"), (units, "units")):
        unknown = [k for k in mapping if k not in valid or k == "F"]
        if unknown:
            raise ValueError(f"{what} has unknown quantity {unknown[0]!r}; quantities of a "
                             "pneumatic record are t, P, u, x")
    u_name, u_unit = columns.pop("u", "u"), str(units.pop("u", "1"))
    if u_unit not in COMMAND_UNITS:
        raise ValueError(f"unit of the spool command u must be one of "
                         f"{', '.join(COMMAND_UNITS)}, got {u_unit!r}")
    required = ("t", "P") if x is not None else ("t", "P", "x")
    options = {"sep": sep, "decimal": decimal, "comment": comment, "encoding": encoding,
               "skiprows": skiprows}
    table = read_table(data, required=required, columns=columns, units=units, min_rows=3,
                       P_offset=P_offset, **options)
    u = _command_column(data, u_name, u_unit, options, table.where)
    if u.size != table["t"].size:
        raise ValueError(f"columns must have equal lengths: {u_name!r} has {u.size} rows, "
                         f"{table.names['t']!r} has {table['t'].size}")
    if x is None:
        xs = table["x"]
        far = int(np.argmax(np.abs(xs - xs[0])))
        if np.ptp(xs) > HELD_SPREAD:
            raise ValueError(f"contraction column {table.names['x']!r} must be held (within "
                             f"{HELD_SPREAD * 1e3:g} mm): the muscle is held at a fixed length "
                             f"for a pneumatic record, but {table.where(far)} is "
                             f"{xs[far] * 1e3:.4g} mm against {xs[0] * 1e3:.4g} mm at the "
                             "start")
        x = float(np.mean(xs))
    elif not math.isfinite(float(x)):
        raise ValueError(f"x (the held contraction) must be finite, got {x!r}")
    return {"t": table["t"], "P": table["P"], "u": u, "x": float(x), "lines": table.lines,
            "source": table.source, "P_offset": table.P_offset}


# -- the model -----------------------------------------------------------------------------


class _Problem:
    """The records, the fixed parameters and the stacked simulation of the drive's model."""

    def __init__(self, records, free, valve, chamber, added, rtol):
        self.records, self.free = records, tuple(free)
        self.valve, self.chamber = valve, chamber
        self.added = np.asarray(added, float)
        self.x = np.array([r["x"] for r in records])
        self.rtol = float(rtol)
        self.runs = 0
        # every record on its own clock from its first sample; the integration runs
        # through the union of the command changes, and between two of them every
        # record's command is constant
        rel = [r["t"] - r["t"][0] for r in records]
        edges = [tr[1:][np.diff(r["u"]) != 0.0] for tr, r in zip(rel, records, strict=True)]
        end = max(float(tr[-1]) for tr in rel)
        self.edges = np.unique(np.concatenate([[0.0, end], *edges]))
        self.times = np.unique(np.concatenate(rel))
        self.index = [np.searchsorted(self.times, tr) for tr in rel]
        self.rel = rel
        # each segment's command per record: the sample at or before its start
        self.commands = np.array([[r["u"][max(np.searchsorted(tr, e, side="right") - 1, 0)]
                                   for r, tr in zip(records, rel, strict=True)]
                                  for e in self.edges[:-1]])
        self.spool0 = np.array([r["u"][0] for r in records])

    def volume_offsets(self):
        """V(x) - V0 of each record [m^3]: the braid's growth and the added volume."""
        return chamber_volume(self.x, 0.0, self.chamber["V1"], self.chamber["V2"]) + self.added

    def simulate(self, thetas, P0):
        """Pressures of every record for each parameter copy.

        ``thetas`` (copies x free) and ``P0`` (copies x records); returns one array
        (copies x samples) per record.
        """
        n_rec, n_copy = len(self.records), thetas.shape[0]
        values = {k: np.full((n_rec, n_copy), float({**self.valve, **self.chamber}[k]))
                  for k in PNEUMATIC_FREE}
        for j, k in enumerate(self.free):
            values[k] = np.broadcast_to(thetas[:, j], (n_rec, n_copy)).copy()
        C, b, tau, V0 = values["C"], values["b"], values["tau"], values["V0"]
        V0 = V0 + self.added[:, None]
        x = self.x[:, None]
        v, c = self.valve, self.chamber
        tau = np.maximum(tau, 1e-300)
        spool = np.broadcast_to(self.spool0[:, None], (n_rec, n_copy)).copy()
        y = np.asarray(P0, float).T.reshape(-1).copy()
        out = np.empty((n_rec * n_copy, self.times.size))

        def rhs(t, P, start, s0, a):
            s = a + (s0 - a) * np.exp(-(t - start) / tau)
            m_dot = valve_mass_flow(s, P.reshape(n_rec, n_copy), C, b, v["P_supply"],
                                    v["P_atm"], v["T_supply"], r_lam=v["r_lam"])
            return chamber_pressure_rate(P.reshape(n_rec, n_copy), m_dot, x, 0.0, V0,
                                         c["V1"], c["V2"], c["n"], c["T"],
                                         c["P_atm"]).reshape(-1)

        lo = 0
        for k, (start, stop) in enumerate(zip(self.edges[:-1], self.edges[1:], strict=True)):
            a = np.broadcast_to(self.commands[k][:, None], (n_rec, n_copy))
            hi = int(np.searchsorted(self.times, stop, side="left"))
            t_eval = np.append(self.times[lo:hi], stop)
            sol = solve_ivp(rhs, (start, stop), y, method="LSODA", t_eval=t_eval,
                            args=(start, spool, a), rtol=self.rtol,
                            atol=self.rtol * _P_SCALE)
            if sol.status != 0 or sol.y.shape[1] != t_eval.size:
                raise RuntimeError(f"the drive's model could not be integrated from "
                                   f"{start:g} to {stop:g} s: {sol.message}")
            out[:, lo:hi] = sol.y[:, :-1]
            y = sol.y[:, -1]
            spool = a + (spool - a) * np.exp(-(stop - start) / tau)
            lo = hi
        if lo < self.times.size:                 # the last sample, at the last edge
            out[:, lo:] = y[:, None]
        self.runs += 1
        stacked = out.reshape(n_rec, n_copy, -1)
        return [stacked[i][:, idx] for i, idx in enumerate(self.index)]


@dataclass(frozen=True)
class PneumaticFit:
    """Outcome of :func:`fit_pneumatics`.

    Parameters
    ----------
    valve : mapping
        The valve's parameters, fitted and fixed, as :func:`~pmctl.proportional_valve`
        takes them: ``C`` [m^3/(s Pa)], ``b``, ``tau`` [s], ``P_supply`` [Pa], ``P_atm``
        [Pa], ``T_supply`` [K], ``r_lam``.
    chamber : mapping
        The chamber's, as :func:`~pmctl.muscle_chamber` takes them: ``V0`` [m^3], ``V1``
        [m^2], ``V2`` [m], ``n``, ``T`` [K], ``P_atm`` [Pa].
    estimates : Estimates
        The free coefficients with ``stderr``, ``intervals`` (95 %) and ``correlation``.
    residual_rms : float
        RMS of the fitted minus the measured pressure over all records [Pa].
    record_rms : tuple of float
        RMS residual of each record [Pa].
    pressure_noise : tuple of float
        White pressure noise [Pa] estimated from each record (fourth differences).
    noise_ratio : float
        The weighted residual's RMS over the degrees of freedom: the residual over the
        pressure noise (floored at :data:`PNEUMATIC_NOISE_FLOOR`), about 1 where the model
        fits.
    initial_pressures : tuple of float
        Fitted gauge pressure [Pa] at each record's first sample.
    at_bounds : tuple of str
        Coefficients that ended at a physical bound (``"tau = 0 s"``); empty when none did.
    P_fitted : list of numpy.ndarray
        The fitted model's pressure [Pa] at each record's samples.
    records : list of dict
        The records as read (``t``, ``P``, ``u``, ``x``, ...).
    provenance : mapping
        The fit's record, as ``save()`` writes it.
    simulations : int
        Stacked integrations the least squares ran.
    """

    valve: Mapping
    chamber: Mapping
    estimates: Estimates
    residual_rms: float
    record_rms: tuple
    pressure_noise: tuple
    noise_ratio: float
    initial_pressures: tuple
    at_bounds: tuple = ()
    P_fitted: list = field(default_factory=list, repr=False)
    records: list = field(default_factory=list, repr=False)
    provenance: Mapping = field(default_factory=dict, repr=False)
    simulations: int = 0

    @property
    def ok(self) -> bool:
        """Whether the model fits: ``noise_ratio`` at most :data:`~pmctl.identify.FIT_TOLERANCE`."""
        return bool(self.noise_ratio <= FIT_TOLERANCE)

    @property
    def stderr(self) -> dict:
        """Standard error of each free coefficient, in its SI unit."""
        return self.estimates.stderr

    @property
    def intervals(self) -> dict:
        """95 % interval ``(low, high)`` of each free coefficient, in its SI unit."""
        return self.estimates.intervals

    @property
    def params(self) -> dict:
        """The parameters as a drive's blocks name them: ``{"pvalve.C": ..., "chamber.V0": ...}``.

        For ``simulate(loop, params=fit.params)`` on a loop whose drive has the default
        block names.
        """
        return {**{f"pvalve.{k}": v for k, v in self.valve.items()},
                **{f"chamber.{k}": v for k, v in self.chamber.items()}}

    def valve_block(self, name="pvalve"):
        """:func:`~pmctl.proportional_valve` with the fitted parameters."""
        return proportional_valve(**self.valve, name=name)

    def chamber_block(self, name="chamber"):
        """:func:`~pmctl.muscle_chamber` with the fitted parameters."""
        return muscle_chamber(**self.chamber, name=name)

    def save(self, path):
        """Write the valve's and the chamber's parameters with units and provenance as JSON.

        Parameters
        ----------
        path : str or path-like
            File to write; :func:`load_pneumatics` reads it back.
        """
        fmt, version = PNEUMATIC_FILE_FORMAT
        document = json_ready({
            "format": fmt, "version": version,
            "valve": {k: {"value": v, "unit": PNEUMATIC_UNITS[k]} for k, v in self.valve.items()},
            "chamber": {k: {"value": v, "unit": PNEUMATIC_UNITS[k]}
                        for k, v in self.chamber.items()},
            "provenance": {"fits": {"pneumatic": dict(self.provenance)}},
        })
        Path(path).write_text(json.dumps(document, indent=2, allow_nan=False) + "\n",
                              encoding="utf-8")

    def plot(self, figure=None):
        """Measured and fitted pressure of every record, the command, and the residuals.

        Parameters
        ----------
        figure : matplotlib.figure.Figure, optional
            Figure to draw into; default a new one.

        Returns
        -------
        matplotlib.figure.Figure
            One column per record: pressure [kPa] measured and fitted with the spool
            command on a second axis (top), residual [kPa] (bottom).
        """
        n = len(self.records)
        fig = figure or Figure(figsize=(4 * n + 1, 5), layout="constrained")
        axes = fig.subplots(2, n, sharex="col", squeeze=False)
        for i, (rec, fitted) in enumerate(zip(self.records, self.P_fitted, strict=True)):
            top, bottom = axes[0, i], axes[1, i]
            top.plot(rec["t"], rec["P"] / 1e3, ".", ms=1, label="measured")
            top.plot(rec["t"], fitted / 1e3, lw=1, label="fitted model")
            command = top.twinx()
            command.step(rec["t"], rec["u"], where="post", color="0.6", lw=0.8)
            command.set_ylim(-1.1, 1.1)
            command.set_ylabel("spool command u")
            top.set_title(f"record {i} (x = {rec['x'] * 1e3:.3g} mm)")
            bottom.plot(rec["t"], (rec["P"] - fitted) / 1e3, lw=0.5)
            bottom.set_title(f"residual RMS {self.record_rms[i] / 1e3:.3g} kPa")
            bottom.set_xlabel("time [s]")
        axes[0, 0].set_ylabel("pressure [kPa]")
        axes[1, 0].set_ylabel("measured - fitted [kPa]")
        axes[0, 0].legend(fontsize="small")
        return fig


def load_pneumatics(path) -> dict:
    """Read a file written by ``PneumaticFit.save()``.

    Parameters
    ----------
    path : str or path-like
        The JSON file.

    Returns
    -------
    dict
        ``{"valve": {...}, "chamber": {...}, "provenance": {...}}``, the first two as
        :func:`~pmctl.proportional_valve` and :func:`~pmctl.muscle_chamber` take them
        (``proportional_valve(**d["valve"])``).

    Raises
    ------
    ValueError
        A file of another format or version, or a parameter the blocks refuse.
    """
    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read the drive's parameters from {path}: {exc}") from None
    fmt, version = PNEUMATIC_FILE_FORMAT
    if not isinstance(document, dict) or (document.get("format"), document.get("version")) \
            != (fmt, version):
        raise ValueError(f"{path} is not a pmctl drive file (format {fmt!r}, version "
                         f"{version})")
    out = {}
    for part, factory, keys, law in (
            ("valve", proportional_valve, _VALVE_KEYS, "proportional_valve"),
            ("chamber", muscle_chamber, _CHAMBER_KEYS, "muscle_chamber")):
        entries = document.get(part) or {}
        values = {k: e["value"] if isinstance(e, Mapping) else e for k, e in entries.items()}
        out[part] = _block_parameters(values, f"{path}: {part}", factory, keys, law)
    out["provenance"] = document.get("provenance", {})
    return out


# -- the fit -------------------------------------------------------------------------------


def _per_record(value, n, what, unit, low=None):
    values = np.broadcast_to(np.asarray(value, float), (n,)) if np.ndim(value) == 0 \
        else np.asarray(value, float)
    if values.shape != (n,) or not np.all(np.isfinite(values)) or (
            low is not None and np.any(values < low)):
        bound = f" >= {low:g} {unit}" if low is not None else f" [{unit}]"
        raise ValueError(f"{what} must be one value{bound} or one per record ({n}), got "
                         f"{value!r}")
    return values


def _checked_free(free):
    free = tuple(free)
    unknown = [k for k in free if k not in PNEUMATIC_FREE]
    if unknown or not free or len(set(free)) != len(free):
        what = (f"unknown coefficient {unknown[0]!r}" if unknown else
                "no coefficient" if not free else "a coefficient given twice")
        raise ValueError(f"free: {what}; give distinct coefficients from "
                         f"{', '.join(PNEUMATIC_FREE)}")
    return tuple(k for k in PNEUMATIC_FREE if k in free)


def _check_identifiable(problem, free, start):
    """Refuse records that cannot identify the free coefficients, saying what to record."""
    records = problem.records
    if not any(np.any(r["u"] != 0.0) for r in records):
        raise ValueError("the spool command is 0 (the valve closed) throughout every record: "
                         "no flow, so none of C, b, V0, tau is seen; record fill and vent "
                         "steps (pneumatic_steps())")
    if "C" in free and "V0" in free:
        offsets = problem.volume_offsets()
        if np.ptp(offsets) <= VOLUME_CONTRAST * start["V0"]:
            raise ValueError(
                "C and V0 cannot both be identified from records at one volume: the "
                "pressure depends on them only through C / V (V = V0 + V1 x + V2 x^2 + the "
                "added volume), and the records' volumes differ by "
                f"{np.ptp(offsets) * 1e6:.3g} cm^3, under {VOLUME_CONTRAST:.0%} of V0; hold "
                "the muscle at two or more lengths (x=), or connect a known volume for some "
                "records (added_volume=), or fix one of them (free without 'C' or 'V0')")
    if "b" in free:
        v = problem.valve
        ratios = []
        for r in records:
            muscle = r["P"] + v["P_atm"]
            ratios.append(np.where(r["u"] > 0.0, muscle / (v["P_supply"] + v["P_atm"]),
                                   np.where(r["u"] < 0.0, v["P_atm"] / muscle, 0.0)))
        highest = float(np.max(np.concatenate(ratios)))
        if highest <= start["b"]:
            raise ValueError(
                "b (critical pressure ratio) cannot be identified from these records: with "
                f"the valve open the pressure ratio (fill: muscle over supply, vent: "
                f"atmosphere over muscle, absolute) never exceeds {highest:.3g}, so at "
                f"b = {start['b']:.3g} (the start) the flow stays choked and does not depend "
                "on b; record fills that run up to near the supply pressure and vents that "
                "run down to near atmosphere, or fix b (free without 'b')")
    if "tau" in free and not any(np.any(np.diff(r["u"]) != 0.0) for r in records):
        raise ValueError("tau (spool time constant) cannot be identified: the spool command "
                         "never changes within a record (the spool is taken as settled at "
                         "the first command); record steps of the command (pneumatic_steps())")


def _warn_supply(records, valve):
    top = max(float(np.max(r["P"])) for r in records)
    if top > 1.05 * valve["P_supply"] + 5e3:
        warnings.warn(f"the records reach {top / 1e3:.4g} kPa, above the supply pressure "
                      f"P_supply = {valve['P_supply'] / 1e3:.4g} kPa (gauge) the fit assumes: "
                      "give the supply pressure of the test (valve={'P_supply': ...}) or "
                      "check the pressure's unit", UserWarning, stacklevel=3)


def fit_pneumatics(records, *, x=None, added_volume=0.0, free=PNEUMATIC_FREE, start=None,
                   valve=None, chamber=None, n=None, bounds="physical", rtol=1e-10,
                   columns=None, units=None, P_offset=None, sep=None, decimal=None,
                   comment=None, encoding=None, skiprows=None):
    """Fit the valve's C, b and tau and the chamber's V0 to pressure records of a held muscle.

    Parameters
    ----------
    records : pandas.DataFrame, mapping, str or list
        Each record a DataFrame, mapping or CSV path with columns ``t`` [s], ``P`` [Pa,
        gauge], ``u`` (spool command -1 to 1, held from each sample to the next) and, unless
        ``x`` is given, ``x`` [m] (see :func:`read_pneumatic_record`). The muscle is held at
        a fixed length in each; the command steps fill and vent it (module notes,
        :func:`pneumatic_steps`). Start each record with the command held (the valve
        closed) for a few spool time constants.
    x : float or list of float, optional
        Held contraction [m] of each record (one value for all); default each record's
        ``x`` column.
    added_volume : float or list of float, default 0.0
        A known volume [m^3] connected to the chamber during each record (a calibrated
        tank), >= 0.
    free : tuple of str, default ("C", "b", "V0", "tau")
        Coefficients to fit; the others stay at ``valve``'s and ``chamber``'s.
    start : mapping, optional
        Start values of free coefficients; default ``valve``'s and ``chamber``'s.
    valve : mapping or NonlinearIOSystem, optional
        :func:`~pmctl.proportional_valve`'s parameters (``C``, ``b``, ``tau``,
        ``P_supply`` [Pa, gauge: the test's supply pressure], ``P_atm``, ``T_supply``,
        ``r_lam``), or such a block; default its defaults.
    chamber : mapping or NonlinearIOSystem, optional
        :func:`~pmctl.muscle_chamber`'s (``V0``, ``V1``, ``V2``, ``n``, ``T``, ``P_atm``),
        or such a block; default its defaults. ``V1`` and ``V2`` give the volume's growth
        with the held contraction.
    n : float, optional
        Polytropic exponent, held fixed, 1 (isothermal) to 1.4; default the chamber's (the
        block's default 1.2).
    bounds : "physical" or None, default "physical"
        "physical": C >= 0, 0 <= b < r_lam, V0 > 0 (the volume of every record > 0),
        tau >= 0; a fit that ends at a bound says so (``at_bounds``, a
        :class:`~pmctl.identify.FitWarning`). None: C and b unbounded below (the model
        still needs tau >= 0, a positive volume and b < r_lam).
    rtol : float, default 1e-10
        Relative tolerance of the integration (absolute: ``rtol`` times 1e5 Pa).
    columns, units : mapping, optional
        Column names and units, as for :func:`read_pneumatic_record`.
    P_offset : float or "auto", optional
        The pressure sensor's reading at zero gauge pressure [Pa], subtracted.
    sep, decimal, comment, encoding, skiprows : optional
        How a file is read; see :func:`~pmctl.identify.data.read_table`.

    Returns
    -------
    PneumaticFit
        ``valve`` and ``chamber`` (fitted and fixed parameters), ``estimates``
        (``stderr``, ``intervals``, ``correlation``), residuals, ``ok``, ``plot()``,
        ``save()`` and the blocks.

    Raises
    ------
    ValueError
        Bad records (naming the file and line), an unknown parameter or free coefficient,
        fewer samples than parameters, or records that cannot identify the free
        coefficients: all at one volume with both C and V0 free, the flow choked
        throughout with b free, no change of the command with tau free, the valve never
        open (the message says what to record).

    Warns
    -----
    pmctl.identify.FitWarning
        When the residual exceeds :data:`~pmctl.identify.FIT_TOLERANCE` (3) times the
        pressure noise estimated from the records, a coefficient ends at its bound, or the
        least squares stops without converging.
    pmctl.identify.IdentifiabilityWarning
        When two free coefficients correlate beyond 0.99 (C and V0 from records at nearby
        volumes) or one has no effect on the records.
    UserWarning
        When the records exceed the supply pressure, and as
        :func:`~pmctl.identify.data.read_table` warns (a gauge pressure reading below 0,
        the noise of a sensor at atmosphere).

    Examples
    --------
    >>> from pmctl.identify import fit_pneumatics, pneumatic_steps, synthetic_pneumatic_record
    >>> truth = {"C": 2.2e-8, "b": 0.35, "tau": 2.5e-3}
    >>> steps = pneumatic_steps((1.0,))             # full opening only: a short example
    >>> records = [synthetic_pneumatic_record(steps, valve=truth, added_volume=v)
    ...            for v in (0.0, 1e-4)]                    # a 100 cm^3 tank for the second
    >>> fit = fit_pneumatics(records, added_volume=[0.0, 1e-4])
    >>> {k: round(fit.valve[k] / truth[k], 6) for k in truth}
    {'C': 1.0, 'b': 1.0, 'tau': 1.0}
    >>> round(fit.chamber["V0"] * 1e6, 3)                   # the default, 91.11 cm^3 [cm^3]
    91.106
    """
    records = [records] if not isinstance(records, (list, tuple)) else list(records)
    if not records:
        raise ValueError("fit_pneumatics needs at least one record")
    free = _checked_free(free)
    v = _block_parameters(valve, "valve", proportional_valve, _VALVE_KEYS, "proportional_valve")
    c = _block_parameters(chamber, "chamber", muscle_chamber, _CHAMBER_KEYS, "muscle_chamber")
    if n is not None:
        c = _block_parameters({**c, "n": n}, "chamber", muscle_chamber, _CHAMBER_KEYS,
                              "muscle_chamber")
    if v["P_atm"] != c["P_atm"]:
        raise ValueError(f"the valve's P_atm ({v['P_atm']:g} Pa) and the chamber's "
                         f"({c['P_atm']:g} Pa) must be the same atmosphere")
    start = dict(start or {})
    unknown = [k for k in start if k not in free]
    if unknown:
        raise ValueError(f"start has {unknown[0]!r}, which is not free (free: "
                         f"{', '.join(free)})")
    first = {**v, **c, **start}
    _block_parameters({k: first[k] for k in _VALVE_KEYS}, "start", proportional_valve,
                      _VALVE_KEYS, "proportional_valve")
    _block_parameters({k: first[k] for k in _CHAMBER_KEYS}, "start", muscle_chamber,
                      _CHAMBER_KEYS, "muscle_chamber")
    if bounds not in ("physical", None):
        raise ValueError(f"bounds must be 'physical' or None, got {bounds!r}")
    if not (isinstance(rtol, (int, float)) and 1e-14 <= rtol <= 1e-3):
        raise ValueError(f"rtol must be a relative tolerance within 1e-14 to 1e-3, got {rtol!r}")
    xs = [None] * len(records) if x is None else \
        _per_record(x, len(records), "x (the held contraction)", "m").tolist()
    added = _per_record(added_volume, len(records), "added_volume", "m^3", low=0.0)
    read = {"columns": columns, "units": units, "P_offset": P_offset, "sep": sep,
            "decimal": decimal, "comment": comment, "encoding": encoding, "skiprows": skiprows}
    data = [read_pneumatic_record(r, x=xi, **read) for r, xi in zip(records, xs, strict=True)]
    problem = _Problem(data, free, v, c, added, rtol)
    n_params = len(free) + len(data)
    n_samples = sum(d["t"].size for d in data)
    if n_samples <= n_params:
        raise ValueError(f"{n_samples} samples for {n_params} parameters (the free "
                         "coefficients and each record's initial pressure)")
    theta0 = np.array([first[k] for k in free])
    _check_identifiable(problem, free, first)
    _warn_supply(data, v)
    offsets = problem.volume_offsets()
    if first["V0"] + offsets.min() <= 0.0:
        raise ValueError(f"the chamber's volume V0 + V1 x + V2 x^2 must be > 0 for every "
                         f"record, got {(first['V0'] + offsets.min()) * 1e6:.4g} cm^3")
    sigma = np.array([white_noise_level(d["P"]) for d in data])
    weight = 1.0 / np.maximum(sigma, PNEUMATIC_NOISE_FLOOR)
    solution = _solve(problem, theta0, data, weight, bounds, offsets)
    theta, P0, J, residuals, at_bounds, converged = solution
    r_w = np.concatenate([res * w for res, w in zip(residuals, weight, strict=True)])
    names = (*free, *(f"P0[{i}]" for i in range(len(data))))
    full = estimates(names, np.concatenate([theta, P0]), J, r_w, keep=range(len(free)))
    est = Estimates(free, full.values, full.covariance, full.dof)
    ratio = math.sqrt(float(r_w @ r_w) / max(est.dof, 1))
    fitted = {**v, **c, **dict(zip(free, theta.tolist(), strict=True))}
    valve_out = MappingProxyType({k: float(fitted[k]) for k in _VALVE_KEYS})
    chamber_out = MappingProxyType({k: float(fitted[k]) for k in _CHAMBER_KEYS})
    rms = [float(np.sqrt(np.mean(res**2))) for res in residuals]
    rms_all = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    record = json_ready({
        "method": "pmctl.identify.fit_pneumatics",
        "fitted": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "free": free, "n": c["n"], "P_supply_Pa": v["P_supply"],
        "x_m": problem.x, "added_volume_m3": added,
        "sources": [source_entry(r) for r in records],
        "columns": {q: dict(columns or {}).get(q, q) for q in ("t", "P", "u")},
        "units": {q: dict(units or {}).get(q, {"t": "s", "P": "Pa", "u": "1"}[q])
                  for q in ("t", "P", "u")},
        "residual_rms": rms_all, "residual_unit": "Pa", "record_rms_Pa": rms,
        "pressure_noise_Pa": sigma, "noise_ratio": ratio, "ok": ratio <= FIT_TOLERANCE,
        "at_bounds": at_bounds, **estimates_record(est),
    })
    for name in free:
        record["estimates"][name]["unit"] = PNEUMATIC_UNITS[name]
    result = PneumaticFit(
        valve_out, chamber_out, est, rms_all, tuple(rms), tuple(float(s) for s in sigma),
        ratio, tuple(float(p) for p in P0), at_bounds,
        [d["P"] + res for d, res in zip(data, residuals, strict=True)], data, record,
        problem.runs)
    _warn_identifiability(est)
    if not result.ok:
        warnings.warn(
            f"the drive's model does not fit the records: residual RMS {rms_all / 1e3:.3g} "
            f"kPa, {ratio:.3g} times the pressure noise estimated from the records "
            f"({', '.join(f'{s:.3g}' for s in sigma)} Pa; more than {FIT_TOLERANCE:g} flags "
            "a fit); likely causes: the supply pressure, the units or the sign of the spool "
            "command, a leak, a flow not proportional to the opening, the held length or "
            "the added volume, or the polytropic exponent n", FitWarning, stacklevel=2)
    if not converged:
        warnings.warn(f"the least squares stopped after {problem.runs} integrations without "
                      "converging: the estimates are not at the optimum (a start far off? "
                      "pass start= closer values)", FitWarning, stacklevel=2)
    if at_bounds:
        warnings.warn(f"{', '.join(at_bounds)}: ended at its physical bound; the records ask "
                      "for less (check the supply pressure, the volumes and the units, or pass "
                      "bounds=None to see the unbounded fit)", FitWarning, stacklevel=2)
    return result


def _solve(problem, theta0, data, weight, bounds, offsets):
    """The least squares: (theta, P0, Jacobian, residuals, at_bounds, converged)."""
    free = problem.free
    r_lam = problem.valve["r_lam"]
    n_free, n_rec = len(free), len(data)
    scale = np.array([abs(t) if t != 0.0 else (0.3 if k == "b" else 1.0)
                      for k, t in zip(free, theta0, strict=True)] + [_P_SCALE] * n_rec)
    P_start = np.array([d["P"][0] for d in data])
    lower = np.full(n_free + n_rec, -np.inf)
    upper = np.full(n_free + n_rec, np.inf)
    # the model needs tau >= 0 and a positive volume whatever the bounds; b < r_lam
    floor = {"C": 0.0 if bounds == "physical" else -np.inf,
             "b": 0.0 if bounds == "physical" else -np.inf,
             "tau": 0.0, "V0": max(0.0, -float(offsets.min()))}
    for j, k in enumerate(free):
        lower[j] = floor[k]
        if k == "b":
            upper[j] = r_lam * (1.0 - 1e-9)
    lo, hi = lower / scale, upper / scale
    q0 = np.concatenate([theta0, P_start]) / scale
    q0 = np.clip(q0, lo, hi)
    measured = np.concatenate([d["P"] for d in data])
    w_all = np.concatenate([np.full(d["t"].size, w) for d, w in zip(data, weight, strict=True)])
    cache = {}

    def evaluate(q):
        key = q.tobytes()
        if key not in cache:
            cache.clear()
            steps = _FD_STEP * np.maximum(np.abs(q), 1.0)
            steps = np.where(q + steps > hi, -steps, steps)
            copies = np.tile(q, (n_free + 2, 1))
            for j in range(n_free):
                copies[j + 1, j] += steps[j]
            copies[-1, n_free:] += steps[n_free:]
            physical = copies * scale
            runs = problem.simulate(physical[:, :n_free], physical[:, n_free:])
            model = np.concatenate(runs, axis=1)               # copies x samples
            r = (model[0] - measured) * w_all
            J = np.empty((measured.size, n_free + n_rec))
            for j in range(n_free):
                J[:, j] = (model[j + 1] - model[0]) * w_all / steps[j]
            column = 0
            for i, run in enumerate(runs):
                part = slice(column, column + run.shape[1])
                J[:, n_free + i] = 0.0
                J[part, n_free + i] = (run[-1] - run[0]) * weight[i] / steps[n_free + i]
                column += run.shape[1]
            cache[key] = (r, J)
        return cache[key]

    best = least_squares(lambda q: evaluate(q)[0], q0, jac=lambda q: evaluate(q)[1],
                         bounds=(lo, hi), method="trf", x_scale=1.0, xtol=1e-10, ftol=1e-10,
                         gtol=1e-10, max_nfev=200)
    q = best.x
    r, J = evaluate(q)
    theta_P = q * scale
    residuals, column = [], 0
    for d, w in zip(data, weight, strict=True):
        residuals.append(r[column:column + d["t"].size] / w)
        column += d["t"].size
    at_bounds = []
    for j, k in enumerate(free):
        # at a bound: active in the solver, or within 1e-6 of it in units of the start value
        near_low, near_high = q[j] - lo[j] < 1e-6, hi[j] - q[j] < 1e-6
        if best.active_mask[j] != 0 or near_low or near_high:
            edge = lower[j] if best.active_mask[j] < 0 or near_low else upper[j]
            unit = PNEUMATIC_UNITS[k]
            at_bounds.append(f"{_WHAT[k]} = {edge:.4g}{' ' + unit if unit else ''}")
    return (theta_P[:n_free], theta_P[n_free:], J / scale, residuals, tuple(at_bounds),
            bool(best.success))


def _warn_identifiability(est):
    """Warn about a coefficient the records do not see and pairs correlated beyond 0.99."""
    for name, var in zip(est.names, np.diag(est.covariance), strict=True):
        if not np.isfinite(var):
            warnings.warn(f"{_WHAT[name]} has no effect on these records and cannot be "
                          "identified from them; fix it or record what the module notes "
                          "describe", IdentifiabilityWarning, stacklevel=3)
    corr = est.correlation
    for i in range(len(est.names)):
        for j in range(i + 1, len(est.names)):
            if abs(corr[i, j]) > CORRELATION_LIMIT:
                a, b = est.names[i], est.names[j]
                hint = ("hold the muscle at lengths further apart, or connect a known volume "
                        "(added_volume=) for some records" if {a, b} == {"C", "V0"} else
                        "record steps at both a large and a small opening")
                warnings.warn(f"{_WHAT[a]} and {_WHAT[b]} are not separately identifiable "
                              f"from these records (correlation {corr[i, j]:+.4f}): their "
                              f"intervals are wide together; {hint}, or fix one of them",
                              IdentifiabilityWarning, stacklevel=3)


