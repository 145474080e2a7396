"""The swing beyond its frequency, calibrated on one sample and predicted on the others.

For each bundled sample and each objective (``fid``, the source design's,
and ``fid+gain+decay``), calibrates with the default factors and budget
(grabtwin.calibrate, MuJoCo, hydraulics none, 2 workers) and evaluates the
calibrated twin on every sample log. Per log and swing direction it prints
the simulated frequency's error, the pressure per metre of grab swing as a
ratio to the recorded one, and the damping ratios, with each log's FID, gain
and decay fidelity: the figures issue #12 sets its acceptance on.

    python benchmarks/swing_fidelity.py [--workers 2] [--keep DIR]

The markdown tables it prints go into BENCHMARKS.md as they are.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from grabtwin.calibrate.api import calibrate
from grabtwin.calibrate.objective import ReplayObjective
from grabtwin.io.datasheet import load_datasheet
from grabtwin.twin.replay import ReplayOptions

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
NAMES = ("sample-01-slew90-L05", "sample-02-slew90-L12", "sample-03-luff-slew-L08")
OBJECTIVES = ("fid", "fid+gain+decay")


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", type=Path, default=None, help="keep the calibrations in this directory")
    args = ap.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="swing-fidelity-"))
    logs = [str(SAMPLES / f"{n}.csv") for n in NAMES]
    options = ReplayOptions(backend="mujoco")
    print("| calibrated on | objective | wall [s] | log | FID | gain fid. | decay fid. | swing | f error | "
          "ζ rec | ζ sim | pressure/m sim÷rec |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in NAMES:
        for objective in OBJECTIVES:
            out = root / f"{name}-{objective.replace('+', '_')}"
            t0 = time.perf_counter()
            res = calibrate(SAMPLES / f"{name}.toml", [SAMPLES / f"{name}.csv"], out, workers=args.workers,
                            objective=objective)
            wall = time.perf_counter() - t0
            calibrated = load_datasheet(res.datasheet_path)
            for log in logs:
                _, doc = ReplayObjective(calibrated, (log,), options, terms=("fid", "gain", "decay"))({})
                entry = doc["logs"][0]
                for direction in ("tangential", "radial"):
                    s = entry["swing"].get(direction)
                    if s is None:
                        continue
                    f_err = None if s["f_sim_hz"] is None else (s["f_sim_hz"] / s["f_real_hz"] - 1) * 100
                    print(f"| {name} | {objective} | {wall:.0f} | {Path(log).stem} | {entry['fid']:.4f} | "
                          f"{_fmt(entry['gain_fidelity'], '.3f')} | {_fmt(entry['decay_fidelity'], '.3f')} | "
                          f"{direction} | {_fmt(f_err, '+.2f')} % | {_fmt(s['zeta_real'], '.4f')} | "
                          f"{_fmt(s['zeta_sim'], '.4f')} | {_fmt(s['gain_ratio'], '.2f')} |", flush=True)
            params = ", ".join(f"{k.split('.')[-1]} {v:.4g}" for k, v in res.parameters.items())
            print(f"| {name} | {objective} | | parameters: {params} | | | | | | | | |", flush=True)


if __name__ == "__main__":
    main()
