"""The ``grabtwin`` command line: a thin layer over the Python API
(``import grabtwin``; grabtwin.calibrate.api, grabtwin.validation.api, ...).

Exit status: 0 success, 1 the run failed (a simulation diverged, an FMU
failed, a check failed, or an unexpected error), 2 bad input (a one-line
message on stderr naming the file, the field and the problem). Every error
is one line on stderr; ``--debug`` (before or after the command name) adds
the traceback.

The helpers the commands share (exit codes, BadInput, argument types, the
replay options) are in grabtwin.cli_args, which the command modules of the
subsystems import; this module imports them to register their commands.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

from grabtwin.cli_args import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    BadInput,
    add_replay_arguments,
    positive_float,
    positive_int,
    replay_options,
)

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_OK", "BadInput", "build_parser", "main"]

# The names the command modules imported from here before grabtwin.cli_args.
_positive_float, _positive_int = positive_float, positive_int

DEBUG_HELP = "on an error, print its traceback too (to report a bug)"


def _load_datasheet(path: str):
    from grabtwin.io.datasheet import load_datasheet

    return load_datasheet(path)


def _load_log(path: str):
    from grabtwin.io.machine_log import read_log

    return read_log(path)


def cmd_urdf(args) -> int:
    from grabtwin.model.parameters import ModelOptions, mechanical_model
    from grabtwin.model.urdf import write_urdf

    ds = _load_datasheet(args.datasheet)
    model = mechanical_model(ds, args.cable_length, ModelOptions(segments=args.segments))
    path = write_urdf(model, args.out)
    print(f"wrote {path} ({model.segments} rope segment{'s' * (model.segments > 1)}, "
          f"cable {model.cable_length_m:g} m)")
    return EXIT_OK


def cmd_simulate(args) -> int:
    from grabtwin.io.machine_log import write_log
    from grabtwin.twin.replay import replay

    options = replay_options(args)  # bad options fail before the files are read
    controller = None
    if args.operator_valve and options.hydraulics != "full":
        raise BadInput(f"--operator-valve: the log's valve_slew goes to the slew FMU's valve; it needs "
                       f"--hydraulics full (got {options.hydraulics})")
    if args.damping is not None:
        if options.hydraulics != "full":
            raise BadInput(f"--damping {args.damping}: the damping acts through the slew FMU's valve; it needs "
                             f"--hydraulics full (got {options.hydraulics})")
        from grabtwin.assist.damping import DampingController, DampingFileError

        try:
            controller = DampingController.from_file(args.damping)
        except DampingFileError as exc:
            raise BadInput(str(exc)) from None
    ds = _load_datasheet(args.datasheet)
    log = _load_log(args.log)
    if controller is None and not args.operator_valve:
        result = replay(ds, log, options)
    else:
        from grabtwin.assist.closed_loop import replay_controlled

        try:
            result = replay_controlled(ds, log, controller, options)
        except ValueError as exc:
            raise BadInput(str(exc)) from None
    comments = (
        f"simulated by grabtwin ({result.backend}, dt {result.timestep_s * 1e3:g} ms, "
        f"{result.segments} rope segment{'s' * (result.segments > 1)}, hydraulics {args.hydraulics})",
        f"datasheet: {args.datasheet}",
        f"replayed log: {args.log}",
        *((f"slew valve: the log's valve_slew through the damping controller of {args.damping}",)
          if controller is not None else
          ("slew valve: the log's valve_slew, nothing closing a loop on the slew angle",)
          if args.operator_valve else ()),
    )
    write_log(args.out, result.columns, comments=comments)
    print(f"wrote {args.out}: {len(result.columns['time'])} samples, "
          f"{result.simulated_time_s:.1f} s simulated in {result.wall_time_s:.2f} s "
          f"(real-time factor {result.real_time_factor:.4f}, {result.backend})")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="grabtwin",
        description="Digital twin of a diaphragm-wall hydraulic grab.",
    )
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("urdf", help="write the machine model as a URDF file",
                       description="Build the machine model from a datasheet at one cable length "
                                   "and write it as URDF (loadable by PyBullet, MuJoCo and URDF viewers).")
    p.add_argument("datasheet", help="machine datasheet (TOML)")
    p.add_argument("--cable-length", type=positive_float, required=True, metavar="M",
                   help="free rope length, sheave to grab [m]")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.urdf")
    p.add_argument("--segments", type=positive_int, default=None, metavar="N",
                   help="rope segments (default: one per 12.5 m of rope, see README)")
    p.set_defaults(func=cmd_urdf)

    p = sub.add_parser("simulate", help="replay a machine log on the twin",
                       description="Replay a recorded machine log: the twin follows the logged slew, "
                                   "luff and cable motion, the grab swings freely; writes the simulated "
                                   "log (joint states, grab position, pressures) at the recorded times.")
    p.add_argument("datasheet", help="machine datasheet (TOML)")
    p.add_argument("log", help="recorded machine log (CSV or Parquet)")
    p.add_argument("--out", type=Path, required=True, metavar="OUT.csv",
                   help="simulated log (CSV, or Parquet by the .parquet suffix)")
    add_replay_arguments(p)
    p.add_argument("--reference", choices=("zero-phase", "causal"), default="zero-phase",
                   help="how the logged angles are smoothed into the drives' references: zero-phase "
                        "(forwards and backwards, the whole log known) or causal (forwards only, as "
                        "grabtwin live has them) (default zero-phase)")
    p.add_argument("--damping", type=Path, default=None, metavar="FILE",
                   help="a damping file (grabtwin tune's DIR/damping.toml): the swing damping controller on the "
                        "slew valve, the log's valve_slew as the operator's intent (needs --hydraulics full)")
    p.add_argument("--operator-valve", action="store_true",
                   help="the log's valve_slew on the slew valve and nothing closing a loop on the slew angle, "
                        "as the machine runs: the carriage's slew, stop and small turns are the twin's own, "
                        "not the log's (needs --hydraulics full; --damping adds its controller to it)")
    p.set_defaults(func=cmd_simulate)

    # Commands that live with their subsystem register themselves.
    from grabtwin.assist import modes_command
    from grabtwin.assist import estimate_command
    from grabtwin.assist import tune_command
    from grabtwin.calibrate import command as calibrate_command
    from grabtwin.commissioning import command as report_command
    from grabtwin.live import command as live_command
    from grabtwin.live import stream as stream_command
    from grabtwin.validation import commands as validation_commands
    from grabtwin.view import command as view_command

    calibrate_command.register(sub)
    validation_commands.register(sub)
    live_command.register(sub)
    stream_command.register(sub)
    view_command.register(sub)
    modes_command.register(sub)
    estimate_command.register(sub)
    tune_command.register(sub)
    report_command.register(sub)
    # --debug also after the command name (grabtwin calibrate ... --debug); a
    # suppressed default leaves the global one in place when it is not given.
    for command_parser in sub.choices.values():
        command_parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
    return parser


def _first_line(exc: BaseException) -> str:
    lines = str(exc).splitlines()
    return lines[0] if lines else type(exc).__name__


def _os_error_text(exc: OSError) -> str:
    """'FILE: problem' of an OSError; its message when it was raised with
    only a message (no filename, no strerror)."""
    if exc.filename is None or exc.strerror is None:
        return _first_line(exc)
    return f"{exc.filename}: {exc.strerror}"


def main(argv: list[str] | None = None) -> int:
    """Run one ``grabtwin`` command; returns its exit status.

    Bad input: one line on stderr, exit 2; a failed run: one line, exit 1;
    any other exception is a bug or an environment problem: one line naming
    it, exit 1, its traceback only with --debug.
    """
    from grabtwin.backends.base import SimulationDiverged
    from grabtwin.fmu_bridge import FmuError
    from grabtwin.io.datasheet import DatasheetError
    from grabtwin.io.machine_log import LogError

    parser = build_parser()
    args = parser.parse_args(argv)
    where = f"grabtwin {args.command}"

    def debug_traceback() -> None:
        if args.debug:
            traceback.print_exc(file=sys.stderr)

    try:
        return args.func(args)
    except (DatasheetError, LogError, BadInput, ValueError) as exc:
        # One line: the first problem; a file with several says how many more.
        debug_traceback()
        lines = str(exc).splitlines() or [type(exc).__name__]
        more = f" (and {len(lines) - 1} more problems)" if len(lines) > 1 else ""
        print(f"{where}: error: {lines[0]}{more}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        debug_traceback()
        print(f"{where}: error: {_os_error_text(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SimulationDiverged, FmuError) as exc:
        debug_traceback()
        print(f"{where}: failed: {_first_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # the catch-all: never a bare traceback without --debug
        debug_traceback()
        hint = "" if args.debug else " (rerun with --debug for the traceback)"
        print(f"{where}: failed: unexpected {type(exc).__name__}: {_first_line(exc)}{hint}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
