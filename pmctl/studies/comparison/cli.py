"""``pmctl tune``: tune one design of the fair comparison on one rig and store its gains."""

from __future__ import annotations

from ..._cli import fail

__all__ = ["register"]


def register(commands):
    """Add the ``tune`` command to the ``pmctl`` sub-parsers.

    Parameters
    ----------
    commands : argparse._SubParsersAction
        The sub-parsers of ``pmctl``.
    """
    from .designs import DESIGNS, STUDY_SETTINGS  # noqa: PLC0415 - numbers for the help

    plants, objective = STUDY_SETTINGS["plants"], STUDY_SETTINGS["objective"]
    constraints, optimiser = STUDY_SETTINGS["constraints"], STUDY_SETTINGS["optimiser"]
    parser = commands.add_parser(
        "tune", help="tune a controller by the comparison's procedure and store its gains",
        description="Tune one design of the fair comparison (pmctl.studies.comparison) on the "
        "ideal or the realistic rig by the one procedure of pmctl.studies.tuning.tune, and add "
        "the result, with the command that regenerates it, to a JSON gains file. The defaults "
        "are the study's settings.")
    parser.add_argument("--controller", required=True, choices=tuple(DESIGNS),
                        help="the design: a controller and its search space (pbcndo: the "
                        "paper's law; pbcndo-generalised: slope and stiffness free too)")
    parser.add_argument("--rig", required=True, choices=("ideal", "realistic"))
    parser.add_argument("--plants", type=int, default=plants["n"],
                        help=f"number of tuning plants (default {plants['n']})")
    parser.add_argument("--uncertainty", type=float, default=plants["uncertainty"],
                        help="half-width of the uniform factor on every coefficient "
                        f"(default {plants['uncertainty']:g})")
    parser.add_argument("--plant-seed", type=int, default=plants["seed"],
                        help=f"seed of the plants (default {plants['seed']})")
    parser.add_argument("--statistic", default=plants["statistic"],
                        help=f"mean, median, max or pNN over the plants (default "
                        f"{plants['statistic']})")
    parser.add_argument("--t-end", type=float, default=objective["T"],
                        help=f"simulated time [s] (default {objective['T']:g})")
    parser.add_argument("--max-pole", type=float, default=constraints["max_pole"],
                        help="bandwidth cap on the linearised loop [rad/s] (default "
                        f"{constraints['max_pole']:g})")
    parser.add_argument("--max-pressure-rate", type=float,
                        default=constraints["max_pressure_rate"],
                        help="largest pressure rate on any plant [Pa/s] (default "
                        f"{constraints['max_pressure_rate']:g})")
    parser.add_argument("--popsize", type=int, default=optimiser["popsize"],
                        help="members per searched parameter (default "
                        f"{optimiser['popsize']})")
    parser.add_argument("--maxiter", type=int, default=optimiser["maxiter"],
                        help=f"generations after the first (default {optimiser['maxiter']})")
    parser.add_argument("--seed", type=int, default=optimiser["seed"],
                        help=f"seed of differential evolution (default {optimiser['seed']})")
    parser.add_argument("--key", default=None,
                        help="key of the entry in the file (default <controller>/<rig>)")
    parser.add_argument("--out", required=True, metavar="JSON",
                        help="gains file to add the entry to (created if missing)")
    parser.set_defaults(run=run)


def run(args):
    """Run ``pmctl tune``; return the exit code (2 on bad input).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.

    Returns
    -------
    int
        0 on success, 2 on bad input (one line on stderr).
    """
    from .designs import save_entry, tune_design  # noqa: PLC0415 - loaded when run

    settings = {
        "plants": {"n": args.plants, "uncertainty": args.uncertainty, "seed": args.plant_seed,
                   "statistic": args.statistic},
        "objective": {"T": args.t_end},
        "constraints": {"max_pole": args.max_pole, "max_pressure_rate": args.max_pressure_rate},
        "optimiser": {"popsize": args.popsize, "maxiter": args.maxiter, "seed": args.seed},
    }
    try:
        if args.popsize < 1 or args.maxiter < 0:
            raise ValueError(f"--popsize must be >= 1 and --maxiter >= 0, got {args.popsize} "
                             f"and {args.maxiter}")
        entry = tune_design(args.controller, args.rig, settings=settings, out=args.out,
                            key=args.key)
        key = save_entry(entry, args.out, args.key)
    except (ValueError, OSError) as exc:
        return fail(exc)
    gains = ", ".join(f"{k} = {v:.6g}" for k, v in entry["gains"].items())
    notes = [f"at a bound: {', '.join(entry['at_bounds'])}"] if entry["at_bounds"] else []
    if entry["on_pole_cap"]:
        notes.append("on the pole cap")
    if not entry["feasible"]:
        notes.append("INFEASIBLE")
    print(f"{key}: {gains}; score {1e3 * entry['score']:.4g} mm, fastest pole "
          f"{entry['fastest_pole'] or float('nan'):.4g} rad/s, {entry['simulations']} "
          f"simulations in {entry['seconds']:.0f} s" + (f" ({'; '.join(notes)})" if notes
                                                         else ""))
    print(f"wrote {args.out}")
    return 0
