"""The main job's calibration with each refiner (scipy, optimistix), side by side.

Runs the README's main job (``python -m grabtwin.calibrate.main_job``: the
sample-01 log, the default design of 30 LHS runs + the initial point, a
refinement budget of 30 evaluations over 2 starts, MuJoCo, one worker per
core) once per refiner and repeat, each a fresh process into a fresh
directory (``--fresh``), the refiners alternating in order from one repeat
to the next so that a change of machine load falls on both. Prints, per
refiner, the medians over the repeats of

* the command's wall time (process start to exit: imports, jax's included,
  and plots) and the calibration's own (result.json's timing.wall_s), with
  its refinement phase (last design result to last refinement result:
  solver compilation included);
* the refinement's evaluations (new runs; the budget is an upper bound) and
  its starts' stop reasons;
* the design's best FID and the calibrated FID,

then each run's figures. Both refiners are deterministic, so the FIDs and
evaluation counts repeat exactly; only the times vary.

    python benchmarks/refine_compare.py [--repeats 3] [--refiners scipy,optimistix] [--sample NAME]
        [--markdown]

``--sample`` runs the same settings on another bundled sample (the command,
not the main job, as the main job is sample-01 only).

Other sessions may load the machine; the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from grabtwin.calibrate.main_job import MAIN_JOB_SAMPLE, sample_files


def run_once(refiner: str, out: Path, sample: str) -> dict:
    if sample == MAIN_JOB_SAMPLE:
        cmd = [sys.executable, "-m", "grabtwin.calibrate.main_job", "--out", str(out), "--fresh", "--refiner", refiner]
    else:  # the main job's settings (the command's defaults) on another bundled sample
        ds, log = sample_files(sample)
        cmd = [sys.executable, "-m", "grabtwin.cli", "calibrate", str(ds), str(log), "--out", str(out), "--fresh",
               "--refiner", refiner]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{refiner}: calibration failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    result = json.loads((out / "result.json").read_text())
    assert result["settings"]["refiner"] == refiner, result["settings"]
    t = result["timing"]
    return {
        "refiner": refiner,
        "command_s": wall,
        "calibration_s": t["wall_s"],
        "design_s": t["design_wall_s"],
        "refine_s": t["refine_wall_s"] or 0.0,
        "refine_evaluations": result["runs_by_phase"]["refine"],
        "budget": result["settings"]["refine_budget"],
        "stop_reasons": "/".join(s["stop_reason"] for s in result["refine_starts"]),
        "fid_initial": result["fid_initial"],
        "fid_design": result["fid_design_best"],
        "fid": result["fid"],
        "best_phase": result["best_run"]["phase"],
        "executor": result["settings"]["executor"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--refiners", default="scipy,optimistix")
    ap.add_argument("--sample", default=MAIN_JOB_SAMPLE,
                    help="another bundled sample, with the main job's settings (default: the main job's)")
    ap.add_argument("--markdown", action="store_true", help="print the medians as a BENCHMARKS.md table")
    args = ap.parse_args()
    refiners = [r.strip() for r in args.refiners.split(",") if r.strip()]

    runs: list[dict] = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="grabtwin-refine-") as tmp:
        for rep in range(args.repeats):
            order = refiners if rep % 2 == 0 else refiners[::-1]
            for refiner in order:
                runs.append(run_once(refiner, Path(tmp) / f"{refiner}-{rep}", args.sample))
                r = runs[-1]
                print(f"  repeat {rep + 1} {refiner:10s} command {r['command_s']:5.1f} s, calibration "
                      f"{r['calibration_s']:5.1f} s (refinement {r['refine_s']:4.1f} s, {r['refine_evaluations']} "
                      f"evaluations, {r['stop_reasons']}), FID {r['fid']:.4f}", flush=True)
    load_after = os.getloadavg()

    first = runs[0]
    print(f"\n{args.sample}, {first['executor']}, refinement budget {first['budget']}, "
          f"{args.repeats} repeat(s); load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    rows = [
        ("command wall time (process start to exit)", "command_s", "{:.1f} s"),
        ("calibration (result.json timing.wall_s)", "calibration_s", "{:.1f} s"),
        ("  design (initial + 30 LHS)", "design_s", "{:.1f} s"),
        ("  refinement", "refine_s", "{:.1f} s"),
        ("refinement evaluations", "refine_evaluations", "{:.0f}"),
        ("FID initial", "fid_initial", "{:.4f}"),
        ("FID best of design", "fid_design", "{:.4f}"),
        ("FID calibrated", "fid", "{:.4f}"),
    ]
    med = {r: {k: statistics.median(x[k] for x in runs if x["refiner"] == r) for _, k, _ in rows} for r in refiners}
    reasons = {r: sorted({x["stop_reasons"] for x in runs if x["refiner"] == r}) for r in refiners}
    if args.markdown:
        print("\n| median of " + str(args.repeats) + " | " + " | ".join(refiners) + " |")
        print("|---|" + "---|" * len(refiners))
        for label, key, fmt in rows:
            print(f"| {label.strip()} | " + " | ".join(fmt.format(med[r][key]) for r in refiners) + " |")
        print("| stop reasons of the 2 starts | " + " | ".join(", ".join(reasons[r]) for r in refiners) + " |")
    else:
        print(f"{'median':44s}" + "".join(f"{r:>14s}" for r in refiners))
        for label, key, fmt in rows:
            print(f"{label:44s}" + "".join(f"{fmt.format(med[r][key]):>14s}" for r in refiners))
        print(f"{'stop reasons':44s}" + "".join(f"{', '.join(reasons[r]):>14s}" for r in refiners))


if __name__ == "__main__":
    main()
