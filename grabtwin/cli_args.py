"""What every ``grabtwin`` command shares: exit codes, the bad-input error,
argument types and the replay options.

grabtwin.cli builds the parser and runs the commands; the commands that live
with their subsystem (grabtwin.calibrate.command, grabtwin.validation.commands,
grabtwin.live.command, grabtwin.live.stream) import their helpers from here,
never from grabtwin.cli, so that the command line has no import circle. This
module imports nothing heavy at import time.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
from pathlib import Path

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_FAILED",
    "EXIT_OK",
    "BadInput",
    "add_replay_arguments",
    "check_mapping_arguments",
    "mapping_problem",
    "positive_float",
    "positive_int",
    "replay_options",
    "stop_on_signals",
]

EXIT_OK = 0
EXIT_FAILED = 1  # the run failed: a simulation diverged, an FMU failed, a check failed, an unexpected error
EXIT_BAD_INPUT = 2  # the user must fix an input; one line on stderr says what


class BadInput(ValueError):
    """An input problem the user must fix; its message is the whole story
    (exit status 2, one line on stderr)."""


def positive_float(text: str) -> float:
    """argparse type: a number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0 (got {text})")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 (got {text})")
    return value


# The drives each --hydraulics mode simulates as FMUs (grabtwin.twin.drives.HYDRAULICS).
FMU_DRIVES = {"none": (), "slew": ("slew",), "full": ("slew", "luff")}


def mapping_problem(hydraulics: str, slew_mapping, luff_mapping, *, cli: bool) -> str | None:
    """Why an FMU mapping given for a drive that ``hydraulics`` does not
    simulate as an FMU would be ignored (None: nothing is ignored).

    ``cli`` chooses how the message names the settings: the command's
    options (``--slew-mapping``) or the Python keywords (``slew_mapping``).
    """
    drives = FMU_DRIVES.get(hydraulics, ())
    for drive, mapping in (("slew", slew_mapping), ("luff", luff_mapping)):
        if mapping is None or drive in drives:
            continue
        name, mode = (f"--{drive}-mapping", "--hydraulics") if cli else (f"{drive}_mapping", "hydraulics")
        needed = "slew or full" if drive == "slew" else "full"
        return (f"{name} {mapping}: {mode} {hydraulics} does not simulate the {drive} drive as an FMU "
                f"(it is an ideal drive), so the mapping would be ignored; use {mode} {needed}, "
                f"or leave {name} out")
    return None


def check_mapping_arguments(args: argparse.Namespace) -> None:
    """BadInput when --slew-mapping / --luff-mapping is given with a
    --hydraulics that does not use that drive's FMU."""
    problem = mapping_problem(args.hydraulics, getattr(args, "slew_mapping", None),
                              getattr(args, "luff_mapping", None), cli=True)
    if problem is not None:
        raise BadInput(problem)


def replay_options(args: argparse.Namespace):
    """ReplayOptions from the options every simulating command shares
    (after check_mapping_arguments)."""
    from grabtwin.model.parameters import ModelOptions
    from grabtwin.twin.drives import FmuMappings
    from grabtwin.twin.replay import ReplayOptions

    check_mapping_arguments(args)
    return ReplayOptions(
        backend=getattr(args, "backend", "pybullet"), model=ModelOptions(segments=args.segments),
        hydraulics=args.hydraulics, fmus=FmuMappings(slew=args.slew_mapping, luff=args.luff_mapping),
        reference=getattr(args, "reference", "zero-phase"),
    )


def add_replay_arguments(p: argparse.ArgumentParser, *, backend: bool = True) -> None:
    """--backend (unless the command sets its own), --hydraulics, the FMU
    mappings and --segments."""
    if backend:
        p.add_argument("--backend", choices=("pybullet", "mujoco"), default="pybullet",
                       help="physics engine (default pybullet)")
    p.add_argument("--hydraulics", choices=("none", "slew", "full"), default="none",
                   help="drives simulated as FMUs: none (ideal drives, pressure equivalents), slew, "
                        "or full (slew and luff) (default none)")
    p.add_argument("--slew-mapping", type=Path, default=None, metavar="FILE.toml",
                   help="FMU mapping for the slew drive (default: grabtwin's own FMU); "
                        "needs --hydraulics slew or full")
    p.add_argument("--luff-mapping", type=Path, default=None, metavar="FILE.toml",
                   help="FMU mapping for the luff drive (default: grabtwin's own FMU); needs --hydraulics full")
    p.add_argument("--segments", type=positive_int, default=None, metavar="N",
                   help="rope segments (default: one per 12.5 m of rope, see README)")


@contextlib.contextmanager
def stop_on_signals(stop: threading.Event):
    """Within the block, SIGINT and SIGTERM set ``stop`` (the previous
    handlers are put back after it; outside the main thread, where handlers
    cannot be installed, nothing changes).

    The handler sets the event from a thread of its own: it runs in the main
    thread between two bytecodes, possibly while that thread holds the
    event's lock inside ``stop.wait()``, and ``Event.set`` taking that lock
    there waits for itself forever (``grabtwin stream --loop`` hung so on
    SIGINT, once in a CI run)."""
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        threading.Thread(target=stop.set, name="stop-on-signal", daemon=True).start()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
