"""The swing damping and its baselines side by side in the full twin.

    python benchmarks/damping.py [--lengths 5 15 40] [--machines sample example] [--error 0.15]

Each machine, each cable length: the standard 90 deg slew-and-stop
(grabtwin.assist.closed_loop.SlewManoeuvre, both FMUs, 2 bar of white noise
on every pressure, the soft sensor in the loop, PyBullet) uncontrolled,
with the damping controller at the hand-set gains of
tests/fixtures/damping-sample.toml (zeta 0.7, the swing's own frequency,
the slew given back at it; untuned), and with ZV and ZVD shaping of the
operator's command at the map's frequency; then the controller and the
shapers told a cable length whose map frequency is --error off (both
signs). Prints one row per run: residual swing 10 s after the stop against
the uncontrolled one, the slew's end against the uncontrolled end, its
overshoot, the time added until it stays within 0.5 deg (in swing
periods), whether the pressures stayed clear of tank and relief, and the
valve's range.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from grabtwin.assist.closed_loop import cable_length_for_frequency_error, run_closed_loop, slew_figures
from grabtwin.assist.damping import DampingController, read_damping_file
from grabtwin.assist.shaping import InputShaper
from grabtwin.io.datasheet import load_datasheet

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "tests" / "fixtures" / "damping-sample.toml"
MACHINES = {"sample": ROOT / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml",
            "example": ROOT / "tests" / "fixtures" / "example-machine.toml"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lengths", type=float, nargs="+", default=[5.0, 15.0, 40.0])
    parser.add_argument("--machines", nargs="+", choices=sorted(MACHINES), default=["sample", "example"])
    parser.add_argument("--error", type=float, default=0.15, help="the frequency error of the robustness runs")
    args = parser.parse_args()
    _, settings = read_damping_file(GAINS)
    print("| machine | cable [m] | method | map frequency | residual | end [deg] | overshoot [deg] | "
          "added [periods] | pressures clear | valve | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for machine in args.machines:
        ds = load_datasheet(MACHINES[machine])
        for length in args.lengths:
            uncontrolled = run_closed_loop(ds, length)
            runs = [("damping", 0.0), ("zv", 0.0), ("zvd", 0.0)]
            runs += [(m, e) for e in (args.error, -args.error) for m in ("damping", "zvd")]
            for method, error in runs:
                told = None if error == 0.0 else cable_length_for_frequency_error(ds, length, error)
                controller = (DampingController(ds, settings) if method == "damping" else InputShaper(ds, method))
                start = time.perf_counter()
                run = run_closed_loop(ds, length, controller, fed_cable_length_m=told)
                wall = time.perf_counter() - start
                f = slew_figures(ds, run, uncontrolled)
                print(f"| {machine} | {length:g} | {method} | {error:+.0%} | {f.residual_ratio:.1%} | "
                      f"{f.end_error_deg:+.2f} | {f.overshoot_deg:.2f} | {f.added_periods:.2f} | "
                      f"{'yes' if f.within_pressures else 'no'} | {f.valve_min:+.2f} … {f.valve_max:+.2f} | "
                      f"{wall:.1f} |", flush=True)


if __name__ == "__main__":
    main()
