"""``grabtwin calibrate``: the command over grabtwin.calibrate.api.calibrate.

    grabtwin calibrate DATASHEET LOG [LOG ...] --out DIR [--backend pybullet|mujoco]
        [--hydraulics none|slew|full] [--design lhs|factorial] [--runs N] [--levels L]
        [--workers N] [--scheduler ADDRESS] [--factors FILE.toml] [--refine N]
        [--refiner scipy|optimistix] [--objective fid[+gain][+decay]] [--seed S] [--fresh]

What it does, what it writes and how the default sizes were chosen: see
grabtwin.calibrate.api. This module parses the arguments, calls
``calibrate`` and prints: the plan, a progress bar on stderr, then the FIDs,
the frequency table and the calibrated parameters. Rerunning the same
command resumes from DIR/runs.sqlite; a command whose inputs differ is
refused unless --fresh discards the store.

The main job (grabtwin.calibrate.main_job, the README's quick start) runs
the defaults on the 80 s sample log: the 4 default factors a mechanics-only
replay reads (rope EA, the grab's centre of mass and inertia, the boom's
sideways stiffness; the other 7 are read only by the FMUs or the carriage
with an ideal slew drive, and are left out with a note), so 1 initial + 40
design + at most 40 refinement replays, on MuJoCo, with one worker per core.
Its wall time: BENCHMARKS.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

from grabtwin.calibrate.api import (
    DEFAULT_REFINE_PER_FACTOR,
    DEFAULT_RUNS_PER_FACTOR,
    DESIGNS,
    MAX_FACTORIAL_RUNS,
    OBJECTIVE_VERSION,
    CalibrateInputError,
    resolve_factors,
)
from grabtwin.cli_args import EXIT_FAILED, EXIT_OK, add_replay_arguments

__all__ = [
    "DEFAULT_REFINE_PER_FACTOR",
    "DEFAULT_RUNS_PER_FACTOR",
    "MAX_FACTORIAL_RUNS",
    "OBJECTIVE_VERSION",
    "CalibrateInputError",
    "cmd_calibrate",
    "register",
    "resolve_factors",
]

EXIT_INTERRUPTED = 130


def register(subparsers) -> None:
    """Add this subsystem's commands to the ``grabtwin`` parser."""
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate the datasheet against recorded logs (DOE + refinement)",
        description="Calibrate the twin: a design of experiments over uncertain datasheet values, then a "
                    "bounded Nelder-Mead refinement, maximising the frequency fidelity FID of the replayed "
                    "logs. Resumable: rerun the same command after an interruption.",
    )
    p.add_argument("datasheet", help="machine datasheet with the ballpark values (TOML)")
    p.add_argument("logs", nargs="+", metavar="LOG", help="recorded machine log(s) of this machine (CSV or Parquet)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory (calibrated.toml, result.json, plots, runs.sqlite)")
    # MuJoCo by default here (simulate's default is PyBullet): a design is
    # many replays and MuJoCo replays faster (BENCHMARKS.md, "Calibration"),
    # while the two engines give the same swing frequencies (grabtwin
    # compare), so the calibrated datasheet does not depend on the choice.
    p.add_argument("--backend", choices=("pybullet", "mujoco"), default="mujoco",
                   help="physics engine (default mujoco: the faster one for designs)")
    add_replay_arguments(p, backend=False)
    p.add_argument("--design", choices=tuple(DESIGNS), default="lhs",
                   help="design of experiments: lhs (Latin hypercube, default) or factorial (full factorial)")
    p.add_argument("--runs", type=int, default=None, metavar="N",
                   help=f"Latin hypercube size (default {DEFAULT_RUNS_PER_FACTOR} per factor)")
    p.add_argument("--levels", type=int, default=None, metavar="L",
                   help="levels of every factor in a factorial design (default: the factor file's, 3); "
                        f"a factorial may have at most {MAX_FACTORIAL_RUNS} runs")
    p.add_argument("--refine", type=int, default=None, metavar="N",
                   help=f"refinement budget in evaluations, 0 for none (default {DEFAULT_REFINE_PER_FACTOR} per factor)")
    # Not argparse choices: a bad value is the command's one-line input error
    # (exit 2), named like the other options, and the list lives in refine.py.
    p.add_argument("--refiner", default=None, metavar="scipy|optimistix",
                   help="the refinement's Nelder-Mead: scipy's (default) or optimistix's (JAX); "
                        "BENCHMARKS.md compares them")
    p.add_argument("--objective", default="fid", metavar="fid[+gain][+decay]",
                   help="what the design and refinement maximise: the FID (default), or its mean with the "
                        "swing's pressure-gain fidelity (needs the logs' grab sensors) and/or decay fidelity; "
                        "result.json and the table report all three")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: one per available core; 1 runs in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the evaluations on a dask.distributed scheduler (tcp://host:8786) instead; "
                        "the log files must be readable at the same paths on its workers")
    p.add_argument("--factors", type=Path, default=None, metavar="FILE.toml",
                   help="calibration factors (default: grabtwin/calibrate/default_factors.toml)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the Latin hypercube (default 0)")
    p.add_argument("--fresh", action="store_true",
                   help="discard DIR/runs.sqlite and start over (needed when the inputs changed)")
    p.set_defaults(func=cmd_calibrate)


def _print_plan(plan) -> None:
    if plan.dropped_factors:
        print(f"grabtwin calibrate: note: {len(plan.dropped_factors)} factor(s) cannot change the fidelity with "
              f"--hydraulics {plan.hydraulics} (read only by the FMUs, or the carriage with an ideal slew drive) "
              f"and stay at the datasheet value: "
              f"{', '.join(f.key for f in plan.dropped_factors)}", file=sys.stderr)
    print(plan.describe(), flush=True)


def cmd_calibrate(args) -> int:
    from grabtwin.calibrate.api import CalibrationInterrupted, calibrate
    from grabtwin.calibrate.calibration import CalibrationError

    try:
        result = calibrate(
            args.datasheet, args.logs, args.out, backend=args.backend, hydraulics=args.hydraulics,
            slew_mapping=args.slew_mapping, luff_mapping=args.luff_mapping, segments=args.segments,
            design=args.design, runs=args.runs, levels=args.levels, refine=args.refine, refiner=args.refiner,
            objective=args.objective, workers=args.workers,
            scheduler=args.scheduler, factors=args.factors, seed=args.seed, fresh=args.fresh,
            progress=True, on_start=_print_plan, option_style="cli",
        )
    except CalibrationInterrupted as exc:
        print(f"grabtwin calibrate: interrupted; {exc.store} keeps the finished runs, rerun the same command "
              "to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except CalibrationError as exc:
        print(f"grabtwin calibrate: failed: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_FAILED
    print(result.summary())
    return EXIT_OK
