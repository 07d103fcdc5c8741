"""Figures 15-17: the fair comparison's scores, its Pareto plot and the stable regions.

``pmctl figures --only 15,16,17`` writes them from the committed tuned gains
(:func:`~pmctl.studies.comparison.load_tuned_gains`); figures 15 and 16 share one
scoring of every design on both rigs (:func:`~pmctl.studies.comparison.score_study`).
Each returns a :class:`~pmctl.paper.figures.FigureResult` with its metrics rows.
"""

from __future__ import annotations

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

from ..studies.comparison.designs import DESIGNS
from ..studies.comparison.study import (
    BOOTSTRAP_RESAMPLES,
    SCORING_PLANTS,
    bootstrap,
    over_plants,
    score_study,
    stability_region,
)
from .figures import FigureResult

__all__ = ["COMPARISON_FIGURES", "best_designs", "fig15", "fig16", "fig17"]

_RIGS = {"ideal": "ideal rig", "realistic": "realistic rig (valve, sampling, sensor)"}
_COLOURS = dict(zip(DESIGNS, ("C0", "C1", "C2", "C3", "C4", "C5"), strict=True))
_TOP = 200.0         # mm: where Fig. 15 draws a statistic that failed plants make infinite


def _rows(figure, scores, n):
    """Two metrics rows (median and 95th percentile over the plants) per design and rig."""
    rows = []
    for (_, rig), s in scores.items():
        for what, stat in (("median", "median"), ("95th percentile", "p95")):
            rows.append({"figure": figure, "scenario": f"{rig} rig, {what} of {n} plants",
                         "controller": s.label,
                         "rms_error_m": over_plants(s.rms_error, stat),
                         "max_abs_error_after_first_period_m":
                             over_plants(s.max_error_after_first_period, stat),
                         "iae_m_s": over_plants(s.iae, stat),
                         "peak_pressure_Pa": over_plants(s.peak_pressure, stat)})
    return rows


def best_designs(scores, rig="realistic", count=2):
    """The ``count`` designs with the lowest median RMS error on ``rig``.

    Parameters
    ----------
    scores : dict
        ``{(design, rig): DesignScores}`` from :func:`~pmctl.studies.comparison.score_study`.
    rig : str, default "realistic"
        The rig.
    count : int, default 2
        How many.

    Returns
    -------
    list of str
        Design names, best first.
    """
    ranked = sorted((over_plants(s.rms_error), name) for (name, r), s in scores.items()
                    if r == rig)
    return [name for _, name in ranked[:count]]


def fig15(*, T=10.0, n=SCORING_PLANTS["n"]):
    """Fig. 15: median and 95th-percentile RMS error of every tuned design, both rigs.

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s].
    n : int, default 200
        Fresh scoring plants.

    Returns
    -------
    pmctl.paper.figures.FigureResult
        Two rows (median, 95th percentile over the plants) per design and rig.
    """
    scores = score_study(n, T)
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, rig in zip(axes, _RIGS, strict=True):
        for k, name in enumerate(DESIGNS):
            s = scores[(name, rig)]
            for offset, stat, marker in ((-0.12, "median", "o"), (0.12, "p95", "^")):
                est, low, high = bootstrap(s.rms_error, stat)
                shown = [1e3 * v if np.isfinite(v) else np.nan for v in (est, low, high)]
                ax.errorbar(k + offset, shown[0], yerr=[[shown[0] - shown[1]],
                                                        [shown[2] - shown[0]]],
                            fmt=marker, color=_COLOURS[name], capsize=3,
                            label=("median" if stat == "median" else "95th percentile")
                            if k == 0 else None)
                if not np.isfinite(est):     # failed plants decide it: drawn at the top
                    ax.plot(k + offset, _TOP, marker, color=_COLOURS[name], mfc="none")
            failed = sum(f is not None for f in s.failures)
            if failed:
                ax.annotate(f"{failed} of {len(s.failures)}\nfailed", (k, _TOP),
                            xytext=(0, -14), textcoords="offset points", ha="center",
                            va="top", fontsize=7, color=_COLOURS[name])
        ax.axhline(_TOP, color="0.6", lw=0.6, ls="--")
        ax.set_xticks(range(len(DESIGNS)), [d.label.replace(" (", "\n(") for d in
                                            DESIGNS.values()], fontsize=7)
        ax.set_yscale("log")
        ax.set_title(f"tuned and scored on the {_RIGS[rig]}", fontsize=9)
        ax.grid(True, which="both", axis="y", alpha=0.3)
    axes[0].set_ylabel(f"RMS tracking error over {T:g} s [mm]")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Fig. 15: six designs tuned by one procedure, scored on {n} fresh plants "
                 f"(+/-10 %); realistic rig: 30 ms valve, 10 ms sampling, 10 um steps, 30 um "
                 f"noise\nbars: 95 % bootstrap intervals ({BOOTSTRAP_RESAMPLES} resamples); open "
                 "marks on the dashed line: infinite, because plants whose run failed decide it",
                 fontsize=9)
    return FigureResult(fig, _rows("fig15", scores, n))


def _pareto(points):
    """Indices of the points (x, y) no other point beats in both, by increasing x."""
    order = np.argsort([p[0] for p in points])
    front, best = [], np.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def fig16(*, T=10.0, n=SCORING_PLANTS["n"]):
    """Fig. 16: tracking against pressure rate (valve wear), median over the plants.

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s].
    n : int, default 200
        Fresh scoring plants.

    Returns
    -------
    pmctl.paper.figures.FigureResult
        No rows (the numbers are Fig. 15's).
    """
    scores = score_study(n, T)
    fig = Figure(figsize=(7.5, 5), layout="constrained")
    ax = fig.add_subplot()
    for rig, fill, style in (("ideal", "none", ":"), ("realistic", None, "-")):
        points = []
        for name in DESIGNS:
            s = scores[(name, rig)]
            x = [v / 1e6 for v in bootstrap(s.rms_pressure_rate)]
            y = [1e3 * v for v in bootstrap(s.rms_error)]
            points.append((x[0], y[0]))
            ax.errorbar(x[0], y[0], xerr=[[x[0] - x[1]], [x[2] - x[0]]],
                        yerr=[[y[0] - y[1]], [y[2] - y[0]]], fmt="o", color=_COLOURS[name],
                        mfc=fill or _COLOURS[name], capsize=2,
                        label=DESIGNS[name].label if rig == "realistic" else None)
        front = _pareto(points)
        ax.plot([points[i][0] for i in front], [points[i][1] for i in front], "k" + style,
                lw=0.8, label=f"Pareto front, {rig} rig")
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):        # 1-2-5 labels, none on the minor ticks
        axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FormatStrFormatter("%g"))
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("median RMS pressure rate [MPa/s]")
    ax.set_ylabel("median RMS tracking error [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"Fig. 16: tracking against valve wear, {n} fresh plants (open: ideal rig, "
                 "filled: realistic rig; 95 % intervals)", fontsize=9)
    return FigureResult(fig)


def fig17(*, T=10.0, n=SCORING_PLANTS["n"], valve_taus=(0.0075, 0.015, 0.03, 0.06, 0.12),
          periods=(0.0025, 0.005, 0.01, 0.02, 0.04)):
    """Fig. 17: where the two best designs on the realistic rig stay stable (valve lag, Ts).

    Parameters
    ----------
    T : float, default 10.0
        Simulated time [s] of the scoring that picks the two best; the
        stability runs are one period of eq. 54 (4 s, or T if shorter).
    n : int, default 200
        Fresh scoring plants of that scoring.
    valve_taus, periods : tuple of float, optional
        The grid [s]: valve time constants and sample periods (default as
        :func:`~pmctl.studies.comparison.stability_region`).

    Returns
    -------
    pmctl.paper.figures.FigureResult
        One row per design and grid point (RMS and max error, IAE over the
        second half of the run, peak pressure).
    """
    scores = score_study(n, T)
    names = best_designs(scores)
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    rows = []
    norm = LogNorm(0.1, 100.0)
    for ax, name in zip(axes, names, strict=True):
        region = stability_region(name, valve_taus=valve_taus, periods=periods, T=min(4.0, T))
        rms = 1e3 * np.where(np.isnan(region["rms_error"]), 1e3, region["rms_error"])
        image = ax.imshow(np.clip(rms, 0.1, 100.0), origin="lower", cmap="viridis", norm=norm,
                          aspect="auto")
        for i, Ts in enumerate(periods):
            for j, tau in enumerate(valve_taus):
                ok = bool(region["stable"][i, j])
                ax.text(j, i, f"{rms[i, j]:.2g}" if ok else "unstable", ha="center",
                        va="center", fontsize=7, color="w" if rms[i, j] < 10 else "k")
                rows.append({"figure": "fig17", "scenario": f"valve tau {1e3 * tau:g} ms, Ts "
                             f"{1e3 * Ts:g} ms ({'stable' if ok else 'unstable'})",
                             "controller": DESIGNS[name].label,
                             "rms_error_m": float(region["rms_error"][i, j]),
                             "max_abs_error_after_first_period_m":
                                 float(region["max_abs_error"][i, j]),
                             "iae_m_s": float(region["iae"][i, j]),
                             "peak_pressure_Pa": float(region["peak_pressure"][i, j])})
        design = (periods.index(0.01), valve_taus.index(0.03)) if (
            0.01 in periods and 0.03 in valve_taus) else None
        if design:
            ax.add_patch(_frame(*design))
        ax.set_xticks(range(len(valve_taus)), [f"{1e3 * v:g}" for v in valve_taus])
        ax.set_yticks(range(len(periods)), [f"{1e3 * v:g}" for v in periods])
        ax.set_xlabel("valve time constant [ms]")
        ax.set_title(f"{DESIGNS[name].label}, gains tuned at 30 ms / 10 ms (framed)", fontsize=9)
    axes[0].set_ylabel("sample period Ts [ms]")
    fig.colorbar(image, ax=axes, label="RMS error over 2-4 s [mm]")
    fig.suptitle("Fig. 17: where the two best designs on the realistic rig stay stable (nominal "
                 "plant C, 10 N Coulomb, 10 um / 30 um sensor, 4 s of eq. 54)\nunstable: the run "
                 "fails, RMS error over 2-4 s above 5 mm, or the command at a pressure limit on "
                 "5 % of those samples or more", fontsize=9)
    return FigureResult(fig, rows)


def _frame(row, col):
    return Rectangle((col - 0.5, row - 0.5), 1, 1, fill=False, ec="r", lw=2)


#: Figure number -> function, for the comparison (``pmctl figures --only 15,16,17``).
COMPARISON_FIGURES = {15: fig15, 16: fig16, 17: fig17}
