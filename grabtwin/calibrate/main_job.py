"""The project's main job: calibrate the twin on the bundled sample recording.

    grabtwin calibrate grabtwin/data/sample/sample-01-slew90-L05.toml \
        grabtwin/data/sample/sample-01-slew90-L05.csv --out out/calibration

is what the README's quick start runs; ``python -m grabtwin.calibrate.main_job
[--out DIR] [extra calibrate options]`` runs the same from the installed
package data, wherever the current directory is. The defaults of the command
(design size, refinement budget, workers) are the main job's settings, so the
two cannot drift apart; see grabtwin/calibrate/command.py for how they were
chosen (under three minutes on two cores).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

__all__ = ["MAIN_JOB_SAMPLE", "main", "main_job_args", "sample_files"]

MAIN_JOB_SAMPLE = "sample-01-slew90-L05"
DEFAULT_OUT = Path("out/calibration")


def sample_files(name: str = MAIN_JOB_SAMPLE) -> tuple[Path, Path]:
    """(datasheet, log) of a bundled sample recording."""
    root = Path(str(resources.files("grabtwin.data").joinpath("sample")))
    ds, log = root / f"{name}.toml", root / f"{name}.csv"
    if not (ds.is_file() and log.is_file()):
        raise FileNotFoundError(2, "no such bundled sample", str(log))
    return ds, log


def main_job_args(out: str | Path = DEFAULT_OUT, extra: Sequence[str] = ()) -> list[str]:
    """``grabtwin`` arguments of the main job."""
    ds, log = sample_files()
    return ["calibrate", str(ds), str(log), "--out", str(out), *extra]


def main(argv: Sequence[str] | None = None) -> int:
    from grabtwin.cli import main as cli_main

    argv = list(sys.argv[1:] if argv is None else argv)
    out = DEFAULT_OUT
    if "--out" in argv:
        i = argv.index("--out")
        if i + 1 >= len(argv):
            print("grabtwin main job: error: --out needs a directory", file=sys.stderr)
            return 2
        out = Path(argv[i + 1])
        del argv[i : i + 2]
    return cli_main(main_job_args(out, argv))


if __name__ == "__main__":
    sys.exit(main())
