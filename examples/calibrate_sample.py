"""Calibrate the twin to a bundled sample recording, from Python.

    python examples/calibrate_sample.py [OUT_DIR]

The same calibration as ``grabtwin calibrate`` (here a small design: 8
Latin-hypercube runs and 4 refinement evaluations, where the command's
default is 10 of each per factor). Writes calibrated.toml, result.json,
the plots and the run store to OUT_DIR (default: a temporary directory,
removed at the end); calling it again with the same OUT_DIR resumes from
the store.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import grabtwin
from grabtwin.calibrate.main_job import sample_files


def main(out: Path) -> None:
    datasheet, log = sample_files("sample-01-slew90-L05")  # installed with the package
    result = grabtwin.calibrate(
        datasheet, [log], out,
        runs=8, refine=4,  # a small design: seconds, not the main job's minute
        on_start=lambda plan: print(plan.describe()),
    )
    print(f"FID {result.fid_initial:.4f} (datasheet ballpark) -> {result.fid:.4f} (calibrated)")
    for key, value in result.parameters.items():
        print(f"  {key}: {result.initial_parameters[key]:.6g} -> {value:.6g}")
    print(f"calibrated datasheet: {result.datasheet_path} "
          f"(grab centre of mass {result.datasheet.grab.com_below_attachment_m:.4f} m below its attachment)")
    print(f"{result.result['runs']} runs in {result.result['timing']['wall_s']:.1f} s; outputs in {result.out_dir}")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        with tempfile.TemporaryDirectory(prefix="grabtwin-example-") as tmp:
            main(Path(tmp) / "calibration")
