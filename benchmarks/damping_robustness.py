"""Whether any gains make the damping controller robust to a wrong cable length.

    python benchmarks/damping_robustness.py [--length 15] [--datasheet FILE.toml] [--workers 2]

On the sample machine (or --datasheet) at one cable length: the standard
90 deg slew-and-stop in the full twin (grabtwin.assist.closed_loop, 2 bar of
pressure noise, the soft sensor in the loop) with the damping controller at
a grid of gains (damping ratio 0.5 / 0.9 / 1.2, frequency ratio 0.8 / 1.0,
pole ratio 1), told the right cable length and one whose map frequency is
15 % off either way. Prints one row per run: the residual against the
uncontrolled run, the added slew time in periods, the end error and whether
the pressures stayed clear. Issue #11 asks for <= 30 % with the frequency
15 % off.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from grabtwin.assist.closed_loop import SlewManoeuvre, cable_length_for_frequency_error, run_closed_loop, slew_figures
from grabtwin.assist.damping import DampingController, DampingGains, DampingSettings
from grabtwin.io.datasheet import load_datasheet
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.swing_modes import SwingFrequencyMap

SAMPLE = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"
GRID = [(z, fr, 1.0) for z in (0.5, 0.9, 1.2) for fr in (0.8, 1.0)]
ERRORS = (0.0, 0.15, -0.15)


def _run(args):
    path, length, gains, error = args
    ds = load_datasheet(path)
    told = length if error == 0.0 else cable_length_for_frequency_error(ds, length, error)
    fmap = SwingFrequencyMap.build(mechanical_model(ds, told), None,
                                   cable_range_m=(ds.cable.length_min_m, ds.cable.length_max_m))
    controller = DampingController(ds, DampingSettings((DampingGains(length, *gains),)), frequency_map=fmap)
    return args, run_closed_loop(ds, length, controller, SlewManoeuvre(),
                                 fed_cable_length_m=None if error == 0.0 else told)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=15.0)
    ap.add_argument("--datasheet", type=Path, default=SAMPLE)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    ds = load_datasheet(args.datasheet)
    uncontrolled = run_closed_loop(ds, args.length, None, SlewManoeuvre())
    tasks = [(str(args.datasheet), args.length, g, e) for g in GRID for e in ERRORS]
    print(f"{args.datasheet.name}, L = {args.length:g} m")
    print("| damping ratio | frequency ratio | pole ratio | map frequency | residual | added [periods] | end [deg] "
          "| pressures clear |")
    print("|---|---|---|---|---|---|---|---|")
    with ProcessPoolExecutor(args.workers) as pool:
        for (_, _, (z, fr, pr), e), run in pool.map(_run, tasks):
            f = slew_figures(ds, run, uncontrolled)
            print(f"| {z:g} | {fr:g} | {pr:g} | {e:+.0%} | {f.residual_ratio:.1%} | {f.added_periods:.2f} | "
                  f"{f.end_error_deg:+.2f} | {'yes' if f.within_pressures else 'no'} |", flush=True)


if __name__ == "__main__":
    main()
