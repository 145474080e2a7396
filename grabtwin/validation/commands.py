"""CLI commands of this subsystem (registered by grabtwin.cli), thin layers
over grabtwin.validation.api:

* ``grabtwin compare DATASHEET LOG --out DIR``: the log replayed on both
  engines, their oscillation components compared (``compare``, over
  grabtwin.validation.compare).
* ``grabtwin validate [--out DIR]``: the validation suite against closed
  forms (``validate``, over grabtwin.validation.suite and .cases).

Exit status as grabtwin.cli_args: 0 passed, 1 a check failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from grabtwin.cli_args import EXIT_FAILED, EXIT_OK, add_replay_arguments

DEFAULT_REPORT_DIR = Path("validation-report")


def _tolerance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise argparse.ArgumentTypeError(f"must be a relative deviation between 0 and 1, e.g. 0.01 (got {text})")
    return value


def cmd_compare(args) -> int:
    from grabtwin.validation.api import compare

    run = compare(args.datasheet, args.log, args.out, hydraulics=args.hydraulics, slew_mapping=args.slew_mapping,
                  luff_mapping=args.luff_mapping, segments=args.segments, tolerance=args.tolerance,
                  option_style="cli")
    cmp = run.comparison
    print(f"free segment of the recording: {cmp.segment_s[0]:.2f}-{cmp.segment_s[1]:.2f} s; "
          f"hydraulics {cmp.hydraulics}; deviation = f_{cmp.backends[1]} / f_{cmp.backends[0]} - 1")
    print(run.table())
    print(f"wrote {run.json_path} and {run.plot_path}")
    if run.passed:
        print(f"compare: passed (largest frequency deviation {run.max_frequency_deviation:.2e}, "
              f"tolerance {cmp.tolerance:g})")
        return EXIT_OK
    for line in run.failures:
        print(f"compare: FAILED: {line}")
    return EXIT_FAILED


def cmd_validate(args) -> int:
    from grabtwin.validation.api import validate

    def progress(result) -> None:
        verdict = "passed" if result.passed else ("FAILED to run" if result.error else "FAILED")
        print(f"{result.case.name}: {len(result.rows)} checks {verdict} ({result.wall_time_s:.1f} s)", flush=True)

    result = validate(args.out, cases=args.case or None, progress=progress)
    print(result.table())
    print(f"wrote {result.json_path} and {result.markdown_path}")
    if result.passed:
        print(f"validate: all {len(result.rows)} checks passed ({result.suite.wall_time_s:.1f} s)")
        return EXIT_OK
    for c in result.errors:
        print(f"validate: FAILED: {c.case.name}: the run did not finish: {c.error}")
    for row in result.failures:
        errors = ", ".join(f"{b} {e:+.2e}" for b, e in row.errors.items())
        why = "; ".join(row.problems) if row.problems else f"errors {errors}, tolerance {row.tolerance:g}"
        print(f"validate: FAILED: {row.case}: {row.label}: {row.quantity}: {why}")
    return EXIT_FAILED


def register(subparsers) -> None:
    """Add this subsystem's commands to the ``grabtwin`` parser."""
    from grabtwin.validation.cases import CASE_NAMES

    p = subparsers.add_parser(
        "compare", help="replay a log on PyBullet and MuJoCo and compare their oscillation components",
        description="Replay a recorded log on both physics engines from the same URDF and compare the "
                    "oscillation components (frequency, amplitude) of the pressure signals and the grab's "
                    "motion over the recording's free-oscillation segment. Components are paired one to one "
                    "by frequency; the relative frequency deviation of every pair counts against the "
                    "tolerance, amplitudes are reported. Writes DIR/compare.json and DIR/spectra.png. "
                    "Exit 1 when a deviation exceeds the tolerance.")
    p.add_argument("datasheet", help="machine datasheet (TOML)")
    p.add_argument("log", help="recorded machine log (CSV or Parquet)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="directory for compare.json, spectra.png")
    p.add_argument("--tolerance", type=_tolerance, default=0.01, metavar="REL",
                   help="largest relative frequency deviation between the engines (default 0.01 = 1 %%)")
    add_replay_arguments(p, backend=False)
    p.set_defaults(func=cmd_compare)

    p = subparsers.add_parser(
        "validate", help="run the validation suite against closed-form references",
        description="Run the twin on both engines against closed-form references (pendulums, rope bounce, "
                    "hydraulic natural frequency, static cylinder pressure, swing under a slewing boom); "
                    "print the table and write validation.json and validation.md. Exit 1 on any failure.")
    p.add_argument("--out", type=Path, default=DEFAULT_REPORT_DIR, metavar="DIR",
                   help=f"report directory (default ./{DEFAULT_REPORT_DIR})")
    p.add_argument("--case", action="append", choices=CASE_NAMES, metavar="NAME",
                   help=f"run only this case (repeatable): {', '.join(CASE_NAMES)}")
    p.set_defaults(func=cmd_validate)
