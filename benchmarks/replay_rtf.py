"""Real-time factor of a log replay, per backend and rope segment count.

RTF = wall time / simulated time of the fixed-step loop (model build and
URDF load excluded; they happen once per replay, ~50 ms). Median of
--repeats runs, all configurations interleaved in the same run so that
machine load affects them alike.

    python benchmarks/replay_rtf.py [--repeats 5] [--log NAME] [--segments default 2 4 8]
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
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as onboard
    ds = load_datasheet(SAMPLES / f"{args.log}.toml")
    log = read_log(SAMPLES / f"{args.log}.csv")
    counts = [None if n == "default" else int(n) for n in args.segments]
    configs = [(b, n) for b in ("pybullet", "mujoco") for n in counts]
    rtf = {c: [] for c in configs}
    for _ in range(args.repeats):
        for backend, n in configs:
            r = replay(ds, log, ReplayOptions(backend=backend, model=ModelOptions(segments=n)))
            rtf[(backend, n)].append(r.real_time_factor)
    print(f"log {args.log} ({log.time[-1] - log.time[0]:.0f} s), dt 2 ms, one core, median of {args.repeats}")
    print(f"{'backend':10s} {'segments':>9s} {'RTF median':>11s} {'min':>8s} {'max':>8s}")
    for (backend, n), values in rtf.items():
        label = "default" if n is None else str(n)
        print(f"{backend:10s} {label:>9s} {statistics.median(values):11.4f} {min(values):8.4f} {max(values):8.4f}")


if __name__ == "__main__":
    main()
