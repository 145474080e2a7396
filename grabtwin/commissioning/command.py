"""``grabtwin report DIR [DIR ...] --out report.html``: the command over
grabtwin.commissioning.report.write_report.

Registered in the ``grabtwin`` parser by ``register(sub)``; also runs on its
own: ``python -m grabtwin.commissioning.command DIR ... --out report.html``
(same arguments, same exit status: 0 written, 2 bad input with one line on
stderr naming the directory or file and the problem, 1 anything else).
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

__all__ = ["build_parser", "cmd_report", "main", "register"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2  # as grabtwin.cli_args

DESCRIPTION = (
    "The commissioning report: one self-contained HTML file (images embedded, no network, no scripts) "
    "from the output directories of grabtwin calibrate, grabtwin modes and grabtwin tune. Each DIR is "
    "recognised by its content: a calibration directory has result.json and calibrated.toml (FID before "
    "and after, the calibrated parameters and their bands, the spectra); a frequency-map directory has "
    "modes.csv and modes.json (heat maps, first tangential/radial frequencies over cable length at the "
    "middle luff angle, deviations); a tuning directory has damping.toml and gains.csv (the gains over "
    "cable length, the decay plots, the robustness table of baselines.csv). A DIR that is none of these is "
    "refused, naming what it lacks; missing optional pieces are stated in the report.")


def register(sub) -> None:
    """Add ``report`` to the ``grabtwin`` sub-parsers."""
    p = sub.add_parser("report", help="the commissioning report: one offline HTML file from calibrate/modes/tune "
                                      "output directories", description=DESCRIPTION)
    _arguments(p)
    p.set_defaults(func=cmd_report)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("directories", nargs="+", metavar="DIR",
                   help="an output directory of grabtwin calibrate, modes or tune (recognised by its files)")
    p.add_argument("--out", type=Path, required=True, metavar="REPORT.html", help="the report to write")


def cmd_report(args) -> int:
    from grabtwin.commissioning.report import TITLES, write_report

    result = write_report(args.directories, args.out)
    for kind, directory in result.sections:
        print(f"  {TITLES[kind].lower()}: {directory}")
    print(f"wrote {result.path} ({result.size_bytes / 1024:.0f} KiB, {len(result.sections)} "
          f"section{'s' * (len(result.sections) != 1)})")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grabtwin report", description=DESCRIPTION)
    _arguments(p)
    p.add_argument("--debug", action="store_true", help="on an error, print its traceback too (to report a bug)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the command on its own (as ``grabtwin report`` would)."""
    args = build_parser().parse_args(argv)
    where = "grabtwin report"
    try:
        return cmd_report(args)
    except ValueError as exc:  # ReportInputError, DatasheetError, DampingFileError
        if args.debug:
            traceback.print_exc(file=sys.stderr)
        lines = str(exc).splitlines() or [type(exc).__name__]
        print(f"{where}: error: {lines[0]}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        if args.debug:
            traceback.print_exc(file=sys.stderr)
        text = f"{exc.filename}: {exc.strerror}" if exc.filename and exc.strerror else str(exc)
        print(f"{where}: error: {text}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # never a bare traceback without --debug
        if args.debug:
            traceback.print_exc(file=sys.stderr)
        hint = "" if args.debug else " (rerun with --debug for the traceback)"
        print(f"{where}: failed: unexpected {type(exc).__name__}: {exc}{hint}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
