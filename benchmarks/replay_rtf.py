"""Real-time factor of a log replay, per backend, rope segment count and
hydraulics mode (none: ideal drives; slew: slew FMU; full: slew and luff FMUs).

RTF = wall time / simulated time of the fixed-step loop (model build and
URDF load excluded; they happen once per replay, ~50 ms). Median of
--repeats runs, all configurations interleaved in the same run so that
machine load affects them alike.

    python benchmarks/replay_rtf.py [--repeats 5] [--log NAME] [--segments default 2 4 8]
                                    [--hydraulics none slew full] [--timestep-ms 2]

The timestep is also the FMUs' communication step.
"""

from __future__ import annotations

import argparse
import os
import statistics
from pathlib import Path

from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log
from grabtwin.model.parameters import ModelOptions
from grabtwin.twin.replay import ReplayOptions, replay

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--log", default="sample-01-slew90-L05")
    ap.add_argument("--segments", nargs="+", default=["default", "2", "4", "8"],
                    help="segment counts; 'default' is the model's own choice (1 at 5 m)")
    ap.add_argument("--hydraulics", nargs="+", default=["none"], choices=["none", "slew", "full"])
    ap.add_argument("--timestep-ms", type=float, default=2.0, help="physics and FMU communication step")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as onboard
    ds = load_datasheet(SAMPLES / f"{args.log}.toml")
    log = read_log(SAMPLES / f"{args.log}.csv")
    counts = [None if n == "default" else int(n) for n in args.segments]
    configs = [(b, n, h) for b in ("pybullet", "mujoco") for n in counts for h in args.hydraulics]
    rtf = {c: [] for c in configs}
    for _ in range(args.repeats):
        for backend, n, h in configs:
            r = replay(ds, log, ReplayOptions(backend=backend, model=ModelOptions(segments=n), hydraulics=h,
                                              timestep_s=args.timestep_ms * 1e-3))
            rtf[(backend, n, h)].append(r.real_time_factor)
    print(f"log {args.log} ({log.time[-1] - log.time[0]:.0f} s), dt {args.timestep_ms:g} ms, one core, "
          f"median of {args.repeats}")
    print("| backend | segments | hydraulics | RTF median | min | max | vs none |")
    print("|---|---|---|---|---|---|---|")
    for (backend, n, h), values in rtf.items():
        label = "default" if n is None else str(n)
        base = statistics.median(rtf[(backend, n, "none")]) if (backend, n, "none") in rtf else float("nan")
        med = statistics.median(values)
        print(f"| {backend} | {label} | {h} | {med:.4f} | {min(values):.4f} | {max(values):.4f} | {med / base:.2f}x |")


if __name__ == "__main__":
    main()
