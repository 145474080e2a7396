"""``grabtwin tune``: the command over grabtwin.assist.tune.tune.

    grabtwin tune DATASHEET --out DIR [--cable-length MIN:MAX:N] [--backend pybullet|mujoco]
        [--workers N] [--scheduler ADDRESS] [--runs N] [--refine N] [--fresh]
        [--manoeuvre ANGLE:PERIODS]

What it does and writes: grabtwin.assist.tune. This module parses the
arguments, calls ``tune`` (a line per evaluation on stderr) and prints the
tuned gains per cable length. Rerunning the same command resumes from
DIR/runs.sqlite; a command whose inputs differ is refused unless --fresh
discards the store. Also runnable on its own:
``python -m grabtwin.assist.tune_command DATASHEET --out DIR ...``.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

EXIT_INTERRUPTED = 130
DESCRIPTION = ("Tune the swing damping controller's gains in the full twin (both FMUs, pressure noise, the soft "
               "sensor in the loop): per cable length a Latin hypercube over the closed loop's poles, then a "
               "Nelder-Mead refinement, each evaluation a 90 deg slew-and-stop judged by its residual swing, added "
               "slew time, end error, pressures and valve range; then the tuned controller against a pressure PID "
               "and ZV/ZVD shaping, also with the cable length 15 % off in frequency. Writes DIR/damping.toml (for "
               "DampingController.from_file), gains.csv, baselines.csv, tune.json and the decay plots. Resumable: "
               "rerun the same command after an interruption.")


def _add_arguments(p: argparse.ArgumentParser) -> None:
    from grabtwin.assist.tune import BOX, DEFAULT_CABLE_LENGTHS_M, DEFAULT_REFINE, DEFAULT_RUNS

    box = ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in BOX.items())
    p.add_argument("datasheet", help="machine datasheet (TOML)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory (damping.toml, gains.csv, baselines.csv, tune.json, decay plots, "
                        "runs.sqlite)")
    p.add_argument("--cable-length", default=None, metavar="MIN:MAX:N",
                   help="cable lengths to tune at [m], N log-spaced points (default "
                        f"{', '.join(f'{v:g}' for v in DEFAULT_CABLE_LENGTHS_M)} m clipped to the datasheet's "
                        "[cable] range)")
    p.add_argument("--backend", choices=("pybullet", "mujoco"), default="pybullet",
                   help="physics engine (default pybullet)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default 1: in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the evaluations on a dask.distributed scheduler (tcp://host:8786) instead")
    p.add_argument("--runs", type=int, default=DEFAULT_RUNS, metavar="N",
                   help=f"Latin hypercube points per cable length over {box} (default {DEFAULT_RUNS})")
    p.add_argument("--refine", type=int, default=DEFAULT_REFINE, metavar="N",
                   help=f"Nelder-Mead evaluations per cable length from the best design point, 0 for none "
                        f"(default {DEFAULT_REFINE})")
    p.add_argument("--fresh", action="store_true",
                   help="discard DIR/runs.sqlite and start over (needed when the inputs changed)")
    p.add_argument("--manoeuvre", default=None, metavar="ANGLE:PERIODS",
                   help="the slew-and-stop every run makes: slew angle [deg] and swing periods simulated after "
                        "the residual's window starts (default 90:4, the standard manoeuvre the acceptance "
                        "targets are stated for; smaller ones only for quick checks)")


def register(sub) -> None:
    """Add ``tune`` to the ``grabtwin`` parser's sub-commands."""
    p = sub.add_parser("tune", help="virtual commissioning: tune the swing damping controller in the full twin",
                       description=DESCRIPTION)
    _add_arguments(p)
    p.set_defaults(func=cmd_tune)


def _manoeuvre(text: str | None):
    from grabtwin.assist.closed_loop import SlewManoeuvre
    from grabtwin.cli_args import BadInput

    if text is None:
        return SlewManoeuvre()
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        angle, periods = float(parts[0]), float(parts[1])
    except ValueError:
        raise BadInput(f"--manoeuvre {text!r}: expected ANGLE:PERIODS (deg and swing periods), e.g. 90:4") from None
    if not (0.0 < angle <= 360.0):
        raise BadInput(f"--manoeuvre {text!r}: the angle must be in (0, 360] deg")
    return SlewManoeuvre(angle_deg=angle, after_stop_periods=periods)


def cmd_tune(args) -> int:
    from grabtwin.assist.tune import TuneError, tune
    from grabtwin.cli_args import EXIT_FAILED, EXIT_OK

    manoeuvre = _manoeuvre(args.manoeuvre)
    try:
        result = tune(args.datasheet, args.out, cable_lengths=args.cable_length, backend=args.backend,
                      workers=args.workers, scheduler=args.scheduler, runs=args.runs, refine=args.refine,
                      fresh=args.fresh, manoeuvre=manoeuvre, progress=True, option_style="cli")
    except KeyboardInterrupt:
        print(f"grabtwin tune: interrupted; {Path(args.out) / 'runs.sqlite'} keeps the finished runs, rerun the "
              "same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except TuneError as exc:
        print(f"grabtwin tune: failed: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_FAILED
    print(result.summary())
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """``python -m grabtwin.assist.tune_command``: the command on its own,
    with ``grabtwin``'s exit statuses (0 ok, 1 failed, 2 bad input)."""
    from grabtwin.cli_args import EXIT_BAD_INPUT, EXIT_FAILED

    parser = argparse.ArgumentParser(prog="grabtwin tune", description=DESCRIPTION)
    _add_arguments(parser)
    parser.add_argument("--debug", action="store_true", help="on an error, print its traceback too")
    args = parser.parse_args(argv)
    try:
        return cmd_tune(args)
    except (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        if args.debug:
            traceback.print_exc(file=sys.stderr)
        if isinstance(exc, OSError) and exc.filename is not None and exc.strerror is not None:
            text = f"{exc.filename}: {exc.strerror}"
        else:
            text = (str(exc).splitlines() or [type(exc).__name__])[0]
        print(f"grabtwin tune: error: {text}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:
        if args.debug:
            traceback.print_exc(file=sys.stderr)
        print(f"grabtwin tune: failed: unexpected {type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"
              f"{'' if args.debug else ' (rerun with --debug for the traceback)'}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
