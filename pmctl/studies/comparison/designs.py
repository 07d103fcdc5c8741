r"""The designs of the fair comparison, the one tuning procedure they share, and its file.

Six designs (:data:`DESIGNS`), each a controller name of :data:`~pmctl.CONTROLLERS`
and a search space that frees every design gain of its controller and
observer between log bounds (and fixes the rest):

* ``"pid"``: kp, ki, kd; ``"pbc"``: eta_gain, with the paper's slope = stiffness = 1;
* ``"pbcndo"``: eta_gain and c2 with the paper's law (slope = stiffness = 1);
* ``"pbcndo-generalised"``: eta_gain, slope, stiffness and c2;
* ``"smc"``: slope, switching gain, boundary layer; ``"adrc"``: omega_c, omega_o.

Each is tuned by :func:`tune_design`, which is :func:`pmctl.studies.tuning.tune` with
the settings of :data:`STUDY_SETTINGS` for every design and both rigs:

* plants: 20 plants, +/-10 % on every Table 1 coefficient, seed 0, 10 N
  Coulomb friction, M = 3 kg; score the 90th percentile of the per-plant RMS
  errors (a robust design: good on all but the worst tenth);
* objective: RMS error over one period of eq. 54 (T = 4 s), no pressure-rate weight;
* constraints: every linearised pole slower than 100 rad/s = 1 / Ts (forward
  Euler maps a real pole at -1/Ts to z = 0, half-way to its stability limit
  2 / Ts, and it is a sixth of the 10 ms sampling frequency), and no pressure
  rate above 5 MPa/s on any plant (the 0-600 kPa range in 120 ms: it admits
  tracking, which needs about 0.1 MPa/s, and rejects chatter);
* differential evolution: seed 0, 6 members per searched parameter, 8
  generations after the first, tolerance 0.01, no polish.

The results are kept in ``tuned_gains.json`` next to this module
(:func:`load_tuned_gains`), one entry per design and rig with the command
that regenerates it (``pmctl tune``); an entry records whether its gains
ended at a bound of the space or on the pole cap.
"""

from __future__ import annotations

import json
import math
import shlex
import time
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..scoring import Constraints, Objective, PlantSet, as_rig
from ..tuning import tune

__all__ = ["DESIGNS", "STUDY_SETTINGS", "TUNED_GAINS_FILE", "Design", "load_tuned_gains",
           "save_entry", "tune_design", "tuned_entry"]


@dataclass(frozen=True)
class Design:
    """A controller and the space its gains are tuned over.

    Parameters
    ----------
    controller : str
        One of :data:`~pmctl.CONTROLLERS`.
    label : str
        Name in figures and tables.
    space : dict
        ``{"<block>.<gain>": (low, high)}`` searched on a log scale, or a
        number held fixed, in the parameter's unit (see :func:`pmctl.studies.tuning.tune`).
    """

    controller: str
    label: str
    space: dict


_PAPER_LAW = {"pbc.slope": 1.0, "pbc.stiffness": 1.0}
_ETA = (1.0, 1e4)                # N s/m: the fastest pole (3 + eta) / 3 meets 100 rad/s at 297
_C2 = (1.0, 1e4)                 # N s/m: the observer pole c2 / M meets 100 rad/s at 300

#: The six designs of the study: name -> :class:`Design`. Every bound lies at least a
#: decade beyond where the 100 rad/s cap binds, or well beyond any useful value.
DESIGNS = {
    "pid": Design("pid", "PID", {"pid.kp": (1e5, 1e9), "pid.ki": (1e5, 1e11),
                                 "pid.kd": (1e3, 1e7)}),
    "pbc": Design("pbc", "PBC (paper law)", {"pbc.eta_gain": _ETA, **_PAPER_LAW}),
    "pbcndo": Design("pbcndo", "PBCNDO (paper law)",
                     {"pbc.eta_gain": _ETA, "ndo.c2": _C2, **_PAPER_LAW}),
    "pbcndo-generalised": Design("pbcndo", "PBCNDO (generalised law)",
                                 {"pbc.eta_gain": _ETA, "pbc.slope": (0.1, 1e3),
                                  "pbc.stiffness": (0.1, 1e6), "ndo.c2": _C2}),
    "smc": Design("smc", "SMC", {"smc.slope": (0.1, 1e3), "smc.switching_gain": (0.1, 1e4),
                                 "smc.boundary_layer": (1e-4, 10.0)}),
    "adrc": Design("adrc", "ADRC", {"adrc.omega_c": (0.1, 1e3), "adrc.omega_o": (1.0, 1e4)}),
}

#: The procedure's settings, the same for every design and rig (module notes).
STUDY_SETTINGS = {
    "plants": {"n": 20, "uncertainty": 0.1, "seed": 0, "statistic": "p90"},
    "objective": {"T": 4.0},
    "constraints": {"max_pole": 100.0, "max_pressure_rate": 5e6},
    "optimiser": {"seed": 0, "popsize": 6, "maxiter": 8, "tol": 0.01},
}

#: The committed results of :func:`tune_design`, read by :func:`load_tuned_gains`.
TUNED_GAINS_FILE = "tuned_gains.json"

_OPTIONS = (("plants", "n", "--plants"), ("plants", "uncertainty", "--uncertainty"),
            ("plants", "seed", "--plant-seed"), ("plants", "statistic", "--statistic"),
            ("objective", "T", "--t-end"), ("constraints", "max_pole", "--max-pole"),
            ("constraints", "max_pressure_rate", "--max-pressure-rate"),
            ("optimiser", "popsize", "--popsize"), ("optimiser", "maxiter", "--maxiter"),
            ("optimiser", "seed", "--seed"))


def _settings(overrides):
    """:data:`STUDY_SETTINGS` with ``{"plants": {"n": 3}, ...}`` merged in."""
    merged = {part: dict(values) for part, values in STUDY_SETTINGS.items()}
    for part, values in (overrides or {}).items():
        if part not in merged:
            raise ValueError(f"settings have the parts {', '.join(merged)}, got {part!r}")
        merged[part].update(values)
    return merged


def _command(name, rig, settings, out, key):
    words = ["pmctl", "tune", "--controller", name, "--rig", rig]
    for part, field, option in _OPTIONS:
        value = settings[part][field]
        words += [option, f"{value:g}" if isinstance(value, float) else str(value)]
    return shlex.join([*words, *(["--key", key] if key else []), "--out", str(out)])


def _at_bounds(gains, space, margin=0.01):
    """Searched keys whose value lies within ``margin`` of its log range from a bound."""
    ends = []
    for key, value in gains.items():
        low, high = (math.log10(b) for b in space[key])
        where = (math.log10(value) - low) / (high - low)
        if where < margin or where > 1.0 - margin:
            ends.append(key)
    return ends


def tune_design(name, rig, *, settings=None, out="tuned_gains.json", key=None):
    """Tune one design on one rig by the study's procedure; the entry of the gains file.

    Parameters
    ----------
    name : str
        A key of :data:`DESIGNS`.
    rig : {"ideal", "realistic"}
        The rig (:data:`~pmctl.studies.scoring.IDEAL_RIG` or
        :data:`~pmctl.studies.scoring.REALISTIC_RIG`).
    settings : mapping, optional
        Changes to :data:`STUDY_SETTINGS`, e.g. ``{"plants": {"n": 3}}``.
    out : str, default "tuned_gains.json"
        The file named in the entry's regenerating command.
    key : str, optional
        The entry's key in that file, if not ``"<name>/<rig>"`` (also in the command).

    Returns
    -------
    dict
        JSON-ready: the design, rig and settings, the ``command`` that
        regenerates it, the tuned ``gains`` and ``params`` (with the fixed
        values), the ``score`` [m] (the plant set's 90th percentile of RMS
        error), ``feasible``, the ``fastest_pole`` [rad/s] and whether it is
        ``on_pole_cap`` (within 2 %), the largest pressure rate [Pa/s] on any
        plant, the gains ``at_bounds`` of the space, the numbers of
        evaluations and simulations, the optimiser's message and the wall
        time ``seconds``.

    Examples
    --------
    >>> from pmctl.studies.comparison import tune_design
    >>> entry = tune_design("pbc", "ideal", settings={                  # a small case
    ...     "plants": {"n": 2}, "objective": {"T": 0.5},
    ...     "optimiser": {"popsize": 5, "maxiter": 0}})
    >>> entry["evaluations"], sorted(entry["gains"])
    (5, ['pbc.eta_gain'])
    """
    if name not in DESIGNS:
        raise ValueError(f"design must be one of {', '.join(DESIGNS)}, got {name!r}")
    if rig not in ("ideal", "realistic"):
        raise ValueError(f"rig must be 'ideal' or 'realistic', got {rig!r}")
    design, settings = DESIGNS[name], _settings(settings)
    plants = PlantSet(**settings["plants"])
    constraints = Constraints(**settings["constraints"])
    started = time.perf_counter()
    result = tune(design.controller, design.space, rig=as_rig(rig), plants=plants,
                  objective=Objective(**settings["objective"]), constraints=constraints,
                  **settings["optimiser"])
    seconds = time.perf_counter() - started
    scores = result.plant_scores
    cap = constraints.max_pole
    return {
        "design": name, "controller": design.controller, "label": design.label, "rig": rig,
        "space": {k: list(v) if np.ndim(v) else v for k, v in design.space.items()},
        "settings": settings, "command": _command(name, rig, settings, out, key),
        "gains": result.gains, "params": result.params, "score": result.score,
        "feasible": result.feasible, "fastest_pole": result.fastest_pole,
        "on_pole_cap": bool(cap is not None and result.fastest_pole is not None
                            and result.fastest_pole > 0.98 * cap),
        "max_pressure_rate": (None if scores is None
                              else float(np.max(scores.max_pressure_rate))),
        "at_bounds": _at_bounds(result.gains, design.space),
        "evaluations": len(result.history), "simulations": result.simulations,
        "message": result.message, "seconds": round(seconds, 1),
    }


def _default_file():
    return resources.files("pmctl.studies.comparison").joinpath(TUNED_GAINS_FILE)


def load_tuned_gains(path=None):
    """The tuned-gains file: ``{"<design>/<rig>": entry, ...}`` (see :func:`tune_design`).

    Parameters
    ----------
    path : str or Path, optional
        A file written by ``pmctl tune``; default the committed ``tuned_gains.json``.

    Returns
    -------
    dict
        The entries by key.

    Examples
    --------
    >>> from pmctl.studies.comparison import load_tuned_gains
    >>> entries = load_tuned_gains()
    >>> entries["pbcndo/realistic"]["settings"]["plants"]["statistic"]
    'p90'
    """
    source = _default_file() if path is None else Path(path)
    with source.open() as handle:
        data = json.load(handle)
    if not isinstance(data, dict) or not isinstance(data.get("entries"), dict):
        raise ValueError(f"{path or TUNED_GAINS_FILE} is not a tuned-gains file (no 'entries')")
    return data["entries"]


def tuned_entry(name, rig, path=None):
    """One entry of the tuned-gains file; a ValueError names what is missing.

    Parameters
    ----------
    name : str
        A key of :data:`DESIGNS`.
    rig : {"ideal", "realistic"}
        The rig it was tuned on.
    path : str or Path, optional
        The file; default the committed one.

    Returns
    -------
    dict
        The entry (:func:`tune_design`); ``entry["params"]`` are the loop overrides.
    """
    entries = load_tuned_gains(path)
    key = f"{name}/{rig}"
    if key not in entries:
        raise ValueError(f"no tuned gains for {key!r}; the file has {', '.join(entries)}")
    return entries[key]


def save_entry(entry, path, key=None):
    """Add ``entry`` to the tuned-gains file ``path`` (created if missing), under ``key``.

    Parameters
    ----------
    entry : dict
        From :func:`tune_design`.
    path : str or Path
        The JSON file; other entries are kept.
    key : str, optional
        Default ``"<design>/<rig>"``; an existing entry of that key is replaced.

    Returns
    -------
    str
        The key written.
    """
    path = Path(path)
    data = {"about": "Tuned gains of pmctl's fair comparison (pmctl.studies.comparison); each "
                     "entry holds the command that regenerates it.", "entries": {}}
    if path.exists():
        with path.open() as handle:
            data = json.load(handle)
    key = key or f"{entry['design']}/{entry['rig']}"
    data["entries"][key] = entry
    data["entries"] = dict(sorted(data["entries"].items()))
    path.write_text(json.dumps(data, indent=1, default=_plain) + "\n")
    return key


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    return asdict(value)
