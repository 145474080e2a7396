"""The wall time of ``grabtwin tune`` on its default grid, and what it finds.

    python benchmarks/tune.py [--out DIR] [--workers 2] [--runs 8] [--refine 12] [--lengths 5 15 40]
        [--backend pybullet] [--datasheet FILE.toml]

The sample machine (grabtwin/data/sample/sample-01-slew90-L05.toml, or
--datasheet: the spec's example machine is tests/fixtures/example-machine.toml), the
default cable lengths (5, 15, 40 m), the default budgets (a Latin hypercube
of 8 points and 12 Nelder-Mead evaluations per length), the standard 90 deg
slew-and-stop, two worker processes; always from scratch (fresh). Prints
the wall time, the evaluations run, the tuned gains per length with their
figures and the acceptance targets met, and the residual of every baseline
(uncontrolled, the tuned controller, the pressure PID, ZV and ZVD shaping,
right and 15 % off in frequency).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from grabtwin.assist.tune import DEFAULT_REFINE, DEFAULT_RUNS, FREQUENCY_ERRORS, METHODS, tune

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/grabtwin-bench-tune"))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", type=int, default=DEFAULT_RUNS)
    parser.add_argument("--refine", type=int, default=DEFAULT_REFINE)
    parser.add_argument("--lengths", type=float, nargs="+", default=None, help="default: tune's (5 15 40 m)")
    parser.add_argument("--backend", default="pybullet")
    parser.add_argument("--datasheet", type=Path, default=SAMPLE)
    args = parser.parse_args()
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{args.datasheet.name}, lengths {args.lengths or 'default'}, {args.runs} design + {args.refine} refinement "
          f"runs per length, {args.backend}, {args.workers} workers on {cpus} CPU(s), "
          f"load average {os.getloadavg()[0]:.1f} at the start", flush=True)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    result = tune(args.datasheet, args.out, cable_lengths=args.lengths, backend=args.backend, workers=args.workers,
                  runs=args.runs, refine=args.refine, fresh=True, progress=True)
    wall = time.perf_counter() - t0
    print(f"\nwall time {wall:.1f} s for {result.evaluations_done} closed-loop runs "
          f"({wall / max(result.evaluations_done, 1):.1f} s per run with {args.workers} workers; "
          f"load average {os.getloadavg()[0]:.1f} at the end; main process CPU {time.process_time() - cpu0:.1f} s)\n")
    print(result.summary())
    print("\n| cable [m] | targets | residual | end [deg] | overshoot [deg] | added [s] | added [periods] | "
          "pressures clear | valve | best from | refinement |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r, doc in zip(result.lengths, result.result["lengths"]):
        f = r.figures
        refine = doc["refine"]
        refined = "-" if refine is None else f"{refine['evaluations']} evaluations, {refine['stop_reason']}"
        missed = ", ".join(k for k, v in r.acceptance.items() if not v and k != "all")
        print(f"| {r.cable_length_m:g} | {'all met' if r.acceptance['all'] else 'missed ' + missed} "
              f"| {f.residual_ratio:.2%} | {f.end_error_deg:+.2f} | {f.overshoot_deg:.2f} | {f.added_time_s:+.2f} | "
              f"{f.added_periods:+.2f} | {'yes' if f.within_pressures else 'no'} | {f.valve_min:+.2f} .. "
              f"{f.valve_max:+.2f} | {r.best_phase} (design best {r.doe_best_cost:.3f}) | "
              f"{refined} |")
    print("\nresidual (share of the uncontrolled), frequency error 0 / +15 % / -15 %; PID at its chosen kp:")
    print("| cable [m] | " + " | ".join(m for m in METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    for r in result.lengths:
        cells = []
        for m in METHODS:
            rows = {b.frequency_error: b for b in result.baselines if b.cable_length_m == r.cable_length_m
                    and b.method == m}
            cells.append(" / ".join("failed" if rows.get(e) is None or rows[e].figures is None
                                    else f"{rows[e].figures.residual_ratio:.1%}" for e in FREQUENCY_ERRORS)
                         + (f" (kp {r.pid_kp:.3g})" if m == "pid" and r.pid_kp is not None else ""))
        print(f"| {r.cable_length_m:g} | " + " | ".join(cells) + " |")
    print(f"\nfiles in {args.out}")


if __name__ == "__main__":
    main()
