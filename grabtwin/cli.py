"""The ``grabtwin`` command line.

Exit status: 0 success, 1 the run failed (a simulation diverged, a check
failed), 2 bad input (a one-line message on stderr naming the file, the field
and the problem; no traceback).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grabtwin.backends.base import SimulationDiverged

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


class BadInput(Exception):
    """An input problem the user must fix; its message is the whole story."""


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0 (got {text})")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 (got {text})")
    return value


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
    return 0


def replay_options(args):
    """ReplayOptions from the options every simulating command shares."""
    from grabtwin.model.parameters import ModelOptions
    from grabtwin.twin.drives import FmuMappings
    from grabtwin.twin.replay import ReplayOptions

    return ReplayOptions(
        backend=getattr(args, "backend", "pybullet"), model=ModelOptions(segments=args.segments),
        hydraulics=args.hydraulics, fmus=FmuMappings(slew=args.slew_mapping, luff=args.luff_mapping),
        reference=getattr(args, "reference", "zero-phase"),
    )


def add_replay_arguments(p: argparse.ArgumentParser, *, backend: bool = True) -> None:
    if backend:
        p.add_argument("--backend", choices=("pybullet", "mujoco"), default="pybullet",
                       help="physics engine (default pybullet)")
    p.add_argument("--hydraulics", choices=("none", "slew", "full"), default="none",
                   help="drives simulated as FMUs: none (ideal drives, pressure equivalents), slew, "
                        "or full (slew and luff) (default none)")
    p.add_argument("--slew-mapping", type=Path, default=None, metavar="FILE.toml",
                   help="FMU mapping for the slew drive (default: grabtwin's own FMU)")
    p.add_argument("--luff-mapping", type=Path, default=None, metavar="FILE.toml",
                   help="FMU mapping for the luff drive (default: grabtwin's own FMU)")
    p.add_argument("--segments", type=_positive_int, default=None, metavar="N",
                   help="rope segments (default: one per 12.5 m of rope, see README)")


def cmd_simulate(args) -> int:
    from grabtwin.io.machine_log import write_log
    from grabtwin.twin.replay import replay

    ds = _load_datasheet(args.datasheet)
    log = _load_log(args.log)
    result = replay(ds, log, replay_options(args))
    comments = (
        f"simulated by grabtwin ({result.backend}, dt {result.timestep_s * 1e3:g} ms, "
        f"{result.segments} rope segment{'s' * (result.segments > 1)}, hydraulics {args.hydraulics})",
        f"datasheet: {args.datasheet}",
        f"replayed log: {args.log}",
    )
    write_log(args.out, result.columns, comments=comments)
    print(f"wrote {args.out}: {len(result.columns['time'])} samples, "
          f"{result.simulated_time_s:.1f} s simulated in {result.wall_time_s:.2f} s "
          f"(real-time factor {result.real_time_factor:.4f}, {result.backend})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="grabtwin",
        description="Digital twin of a diaphragm-wall hydraulic grab.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("urdf", help="write the machine model as a URDF file",
                       description="Build the machine model from a datasheet at one cable length "
                                   "and write it as URDF (loadable by PyBullet, MuJoCo and URDF viewers).")
    p.add_argument("datasheet", help="machine datasheet (TOML)")
    p.add_argument("--cable-length", type=_positive_float, required=True, metavar="M",
                   help="free rope length, sheave to grab [m]")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.urdf")
    p.add_argument("--segments", type=_positive_int, default=None, metavar="N",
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
    p.set_defaults(func=cmd_simulate)

    # Commands that live with their subsystem register themselves.
    from grabtwin.calibrate import command as calibrate_command
    from grabtwin.live import command as live_command
    from grabtwin.live import stream as stream_command
    from grabtwin.validation import commands as validation_commands

    calibrate_command.register(sub)
    validation_commands.register(sub)
    live_command.register(sub)
    stream_command.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from grabtwin.fmu_bridge import FmuError
    from grabtwin.io.datasheet import DatasheetError
    from grabtwin.io.machine_log import LogError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (DatasheetError, LogError, BadInput, ValueError) as exc:
        # One line: the first problem; a file with several says how many more.
        lines = str(exc).splitlines() or [type(exc).__name__]
        more = f" (and {len(lines) - 1} more problems)" if len(lines) > 1 else ""
        print(f"grabtwin {args.command}: error: {lines[0]}{more}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"grabtwin {args.command}: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SimulationDiverged, FmuError) as exc:
        print(f"grabtwin {args.command}: failed: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
