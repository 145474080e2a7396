"""Rope discretisation study: swing frequencies of the twin (free swing,
slew and luff held, no damping) against the continuum heavy-rope closed
form, for segment counts and cable lengths. Chooses the default segment
rule in grabtwin.model.parameters (MAX_SEGMENT_LENGTH_M).

    python benchmarks/rope_convergence.py [--backend mujoco] [--lengths 2 5 15 50 100]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from grabtwin.io.datasheet import load_datasheet
from grabtwin.model.parameters import ModelOptions, mechanical_model
from grabtwin.twin.machine import max_stable_timestep_s
from grabtwin.validation.fit import fit_damped_modes
from grabtwin.validation.free_swing import free_swing, hanging_grab
from grabtwin.validation.pendulum import swing_frequencies_hz

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="mujoco")
    ap.add_argument("--lengths", type=float, nargs="+", default=[2.0, 5.0, 15.0, 50.0, 100.0])
    ap.add_argument("--segments", type=int, nargs="+", default=[1, 2, 4, 8])
    args = ap.parse_args()
    ds = load_datasheet(SAMPLES / "sample-01-slew90-L05.toml")
    print(f"backend {args.backend}, tangential swing, luff 64 deg, 20 periods; errors vs closed form")
    print(f"{'L [m]':>6s} {'N':>3s} {'dt [ms]':>8s} {'f1 [Hz]':>9s} {'f1 err':>9s} {'f2 [Hz]':>9s} {'f2 err':>9s}")
    for length in args.lengths:
        for n in args.segments:
            options = ModelOptions(segments=n, bending_damping_ratio=0.0)
            model = mechanical_model(ds, length, options)
            dt = min(2e-3, max_stable_timestep_s(model))
            ref = swing_frequencies_hz(hanging_grab(model, "tangential"), 2)
            rec = free_swing(ds, length, backend=args.backend, duration_s=20.5 / ref[0],
                             luff_rad=math.radians(64), options=options, timestep_s=dt)
            f1, f2 = fit_damped_modes(rec.time_s, rec.grab_com_m[:, 1], ref)
            print(f"{length:6.0f} {n:3d} {dt * 1e3:8.3f} {ref[0]:9.5f} {f1.frequency_hz / ref[0] - 1:+9.2e} "
                  f"{ref[1]:9.5f} {f2.frequency_hz / ref[1] - 1:+9.2e}")


if __name__ == "__main__":
    main()
