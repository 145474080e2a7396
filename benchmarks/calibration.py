"""Wall time and design throughput of one calibration of one sample log.

Runs ``grabtwin calibrate`` as a user would (a fresh process, worker start-up
and plots included) on a bundled sample with a design of --runs points
(default 200) plus --refine refinement evaluations (default 60) on --workers
local workers (default 2), into a temporary directory, and prints:

* the command's wall time (``time``-like, whole process) and its own phases:
  design (initial point + DOE, from the start of the calibration, worker
  start-up included, to the last design result) and refinement;
* design throughput: simulated seconds replayed per wall second of the
  design phase (runs x simulated seconds per run / design wall time);
* the serial reference: one evaluation of the objective in this process
  (replay + components + FID), and the throughput that N perfectly parallel
  workers would reach from it, so the pool's efficiency can be read off;
* initial and calibrated FID.

    python benchmarks/calibration.py [--runs 200] [--refine 60] [--workers 2]
        [--backend pybullet|mujoco] [--sample sample-01-slew90-L05] [--keep DIR]

Other sessions may load the machine; the load average is printed with the
figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"


def serial_evaluation_s(sample: str, backend: str, repeats: int = 3) -> tuple[float, float]:
    """(wall s of one objective evaluation in this process, simulated s per evaluation)."""
    from grabtwin.calibrate.objective import ReplayObjective
    from grabtwin.io.datasheet import load_datasheet
    from grabtwin.twin.replay import ReplayOptions

    obj = ReplayObjective(load_datasheet(SAMPLES / f"{sample}.toml"), (str(SAMPLES / f"{sample}.csv"),),
                          ReplayOptions(backend=backend))
    rec = obj.recorded()[0]
    sim_s = float(rec.log.time[-1] - rec.log.time[0])
    obj({})  # warm-up: first-call imports and caches
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        obj({})
        times.append(time.perf_counter() - t)
    # The fastest of the repeats: the cost without other sessions' load.
    return min(times), sim_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--refine", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--backend", choices=("pybullet", "mujoco"), default="mujoco")
    ap.add_argument("--sample", default="sample-01-slew90-L05")
    ap.add_argument("--keep", type=Path, default=None, help="write the calibration here instead of a temp dir")
    args = ap.parse_args()

    serial_s, sim_s = serial_evaluation_s(args.sample, args.backend)
    with tempfile.TemporaryDirectory(prefix="grabtwin-bench-") as tmp:
        out = args.keep or Path(tmp) / "calibration"
        cmd = [sys.executable, "-m", "grabtwin.cli", "calibrate", str(SAMPLES / f"{args.sample}.toml"),
               str(SAMPLES / f"{args.sample}.csv"), "--out", str(out), "--fresh", "--backend", args.backend,
               "--runs", str(args.runs), "--refine", str(args.refine), "--workers", str(args.workers)]
        load_before = os.getloadavg()
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        load_after = os.getloadavg()
        if proc.returncode != 0:
            sys.exit(f"calibration failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
        result = json.loads((out / "result.json").read_text())

    t = result["timing"]
    ideal = args.workers * sim_s / serial_s
    print(f"calibration of {args.sample} ({sim_s:.0f} s log), {args.backend}, hydraulics none, "
          f"{len(result['factors'])} factors, {args.workers} workers; load average "
          f"{load_before[0]:.2f} before, {load_after[0]:.2f} after")
    print(f"  command wall time            {wall:8.1f} s  (process start to exit, plots included)")
    print(f"  calibration                  {t['wall_s']:8.1f} s  ({result['runs']} evaluations)")
    print(f"  design                       {t['design_wall_s']:8.1f} s  ({t['design_runs_executed_now']} evaluations: "
          f"initial + {args.runs} LHS)")
    if t.get("refine_wall_s") is not None:
        print(f"  refinement                   {t['refine_wall_s']:8.1f} s  ({t['refine_runs_executed_now']} evaluations, "
              f"budget {args.refine})")
    print(f"  design throughput            {t['design_throughput_sim_s_per_wall_s']:8.0f} simulated s / wall s")
    print(f"  serial evaluation            {serial_s:8.2f} s  (replay + components + FID, one process)")
    print(f"  ideal {args.workers}-worker throughput   {ideal:8.0f} simulated s / wall s  "
          f"(pool efficiency {t['design_throughput_sim_s_per_wall_s'] / ideal * 100:.0f} %)")
    print(f"  FID initial {result['fid_initial']:.4f} -> calibrated {result['fid']:.4f}")


if __name__ == "__main__":
    main()
