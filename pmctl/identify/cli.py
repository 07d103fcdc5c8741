"""``pmctl identify``: coefficients of a user's muscle from static and dynamic test files."""

from __future__ import annotations

import argparse
import warnings

from .._cli import fail

__all__ = ["register"]


def _pairs(text):
    """``"P=kPa,x=mm"`` -> ``{"P": "kPa", "x": "mm"}``."""
    pairs = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise argparse.ArgumentTypeError(f"{text!r} must be comma-separated NAME=VALUE pairs, "
                                             "e.g. P=kPa,x=mm")
        pairs[key.strip()] = value.strip()
    return pairs


def register(commands):
    """Add the ``identify`` command to the ``pmctl`` sub-parsers ``commands``.

    Parameters
    ----------
    commands : argparse._SubParsersAction
        The sub-parsers of ``pmctl``.
    """
    cmd = commands.add_parser(
        "identify", help="fit a muscle's coefficients to static (and dynamic) test data")
    cmd.add_argument("--static", required=True, metavar="CSV",
                     help="static test: columns P, x, F (force at rest at held pressures)")
    cmd.add_argument("--dynamic", nargs="+", metavar="CSV", default=[],
                     help="dynamic tests: columns t, P, x with a hanging mass")
    cmd.add_argument("--mass", type=float, nargs="+", metavar="KG",
                     help="mass [kg] of the dynamic tests: one for all, or one per file")
    cmd.add_argument("--spring", choices=("two-range", "one-range"), default="two-range",
                     help="spring law: two lines meeting at a breakpoint, or one line")
    cmd.add_argument("--units", type=_pairs, default={}, metavar="Q=UNIT,...",
                     help="units of the columns, e.g. P=kPa,x=mm (t: s, ms; P: Pa, kPa, MPa, "
                     "bar, psi; x: m, mm, um; F: N, kN)")
    cmd.add_argument("--columns", type=_pairs, default={}, metavar="Q=NAME,...",
                     help="column names when not t, P, x, F, e.g. P=pressure_kpa")
    cmd.add_argument("--out", required=True, metavar="JSON", help="coefficient file to write")
    cmd.add_argument("--plot", metavar="FILE", help="save the fit plots (png, pdf, svg)")
    cmd.set_defaults(run=run)


def run(args):
    """Fit, print and save as ``args`` say; return the exit code.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``pmctl identify`` options.

    Returns
    -------
    int
        0 on success, 2 on bad input (one line on stderr).
    """
    from ..model.files import save_coefficients  # noqa: PLC0415
    from .dynamic import fit_dynamic  # noqa: PLC0415
    from .static import fit_static  # noqa: PLC0415

    try:
        if args.dynamic and not args.mass:
            raise ValueError("--dynamic needs --mass (one value, or one per file)")
        if args.mass and len(args.mass) not in (1, len(args.dynamic)):
            raise ValueError(f"--mass takes one value or one per --dynamic file "
                             f"({len(args.dynamic)}), got {len(args.mass)}")
        _check_outputs(args.out, args.plot)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            static = fit_static(args.static, spring=args.spring, columns=args.columns,
                                units=args.units)
            dynamic = None
            if args.dynamic:
                dynamic = fit_dynamic(args.dynamic, M=args.mass if len(args.mass) > 1
                                      else args.mass[0], static=static, columns=args.columns,
                                      units=args.units)
        result = dynamic or static
        save_coefficients(result.coeffs, args.out)
        if args.plot:
            _plots(static, dynamic, args.plot)
    except (ValueError, OSError) as exc:
        return fail(exc)
    _report(static, dynamic)
    for warning in caught:
        print(f"warning: {warning.message}")
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _check_outputs(out, plot):
    """Refuse, before anything is fitted or written, an output that cannot be written."""
    from pathlib import Path  # noqa: PLC0415

    from matplotlib.figure import Figure  # noqa: PLC0415

    for option, path in (("--out", out), ("--plot", plot)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise ValueError(f"{option} {path}: the folder {Path(path).resolve().parent} does "
                             "not exist")
    if plot is not None:
        formats = Figure().canvas.get_supported_filetypes()
        suffix = Path(plot).suffix.lower().lstrip(".")
        if suffix not in formats:
            raise ValueError(f"--plot {plot}: unknown image format {suffix or '(none)'!r}; "
                             f"use one of {', '.join(sorted(formats))}")


def _report(static, dynamic):
    from ..model.coefficients import COEFFICIENT_UNITS  # noqa: PLC0415

    units = {**COEFFICIENT_UNITS, "P_star": "Pa"}

    def rows(fit):
        for name, (low, high) in fit.intervals.items():
            value = fit.estimates.values[fit.estimates.names.index(name)]
            print(f"  {name:<7} {value:>13.6g}  95 % [{low:.6g}, {high:.6g}] {units[name]}")

    print(f"static fit ({static.spring}, {static.points['P'].size} points): residual RMS "
          f"{static.residual_rms:.4g} N")
    rows(static)
    if dynamic is None:
        print("  damping B0i, B1i, B0d, B1d: 0 (a static test cannot see them; add --dynamic)")
        return
    print(f"dynamic fit ({len(dynamic.record_rms)} records): residual RMS "
          + ", ".join(f"{1e6 * r:.3g}" for r in dynamic.record_rms) + " um")
    rows(dynamic)


def _plots(static, dynamic, path):
    from pathlib import Path  # noqa: PLC0415

    from matplotlib.figure import Figure  # noqa: PLC0415

    fig = Figure(figsize=(10, 9 if dynamic else 4.5), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[1, 1.2]) if dynamic else (fig, None)
    static.plot(top)
    if dynamic is not None:
        dynamic.plot(bottom)
    fig.savefig(Path(path))
