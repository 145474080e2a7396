"""Cost of the oscillation-component analysis of one log (all default
signals, segment detection included): calibration runs it on every
simulated log. Median of --repeats.

    python benchmarks/spectra_speed.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from grabtwin.io.machine_log import read_log
from grabtwin.spectra import signal_components

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    for path in sorted(SAMPLES.glob("*.csv")):
        cols = read_log(path).columns
        signal_components(cols)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            signal_components(cols)
            times.append(time.perf_counter() - t0)
        print(f"{path.name}: {statistics.median(times) * 1e3:.0f} ms median of {args.repeats}")


if __name__ == "__main__":
    main()
