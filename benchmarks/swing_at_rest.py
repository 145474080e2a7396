"""Whose decay does a replay measure: the twin's swing, or the log's carriage?

A replay makes the twin's carriage and boom follow the log's slew and luff
angles (grabtwin.twin.replay, 1 Hz references). While the machine stands
after a slew, those angles still move: the recorded carriage turns back and
forth by a fraction of a milliradian under the swing's pull (the ring's
friction loops, benchmarks/slew_stiction.py). Followed, that motion is an
input the twin did not make, phased by the real swing, and it can take
energy out of the twin's swing or put it in.

This replays each bundled sample twice on one calibrated twin (the main
job's, fitted to ``--fit``): as grabtwin does, and **held at rest**
(grabtwin.twin.replay.hold_at_rest): over the log's free segment (the one
every figure is measured on) the slew and luff references stay at their
values at its start, so the swing there is the twin's own. Each with the
slew ring as the datasheet gives it (sliding) and sticking (Dahl:
``--ring-friction`` times the datasheet's friction, ``--ring-stiffness``),
and under ``--hydraulics`` none and slew. Last, on the full twin with the
log's ``valve_slew`` on the slew valve and nothing closing a loop on the
slew angle (grabtwin.assist.closed_loop.replay_controlled without a
controller): the machine as the operator drives it, its slew, its stop and
its small turns after it the twin's own. Per run: the tangential swing's
frequency error, its damping ratio simulated over recorded, its pressure
per metre simulated over recorded, the radial swing's damping ratio, and
the carriage's own small motion in the free segment (RMS about its mean,
recorded beside it).

Also printed: the stiffness with which each drive holds the carriage, the
ideal drive's tracking PD (kp) against the locked oil column of the
datasheet's slew drive, 2 beta (n D i / 2 pi)^2 eta / V.

    python benchmarks/swing_at_rest.py [--fit sample-02-slew90-L12] [--workers 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from grabtwin.assist.closed_loop import replay_controlled
from grabtwin.calibrate.api import calibrate
from grabtwin.calibrate.objective import ReplayObjective
from grabtwin.io.datasheet import load_datasheet, with_values
from grabtwin.io.machine_log import read_log
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.drives import tracking_gains_for
from grabtwin.twin.replay import ReplayOptions, hold_at_rest

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
NAMES = ("sample-01-slew90-L05", "sample-02-slew90-L12", "sample-03-luff-slew-L08")


def carriage_rms_mrad(columns, segment) -> float:
    t = np.asarray(columns["time"])
    a = np.asarray(columns["slew_angle"])[(t >= segment[0]) & (t <= segment[1])]
    return float(np.std(a)) * 1e3


def run(job):
    sheet_path, log_path, hydraulics, ring, mode, friction, stiffness = job
    ds = load_datasheet(sheet_path)
    if ring == "sticking":
        ds = with_values(ds, {"upper_carriage.slew_friction_nm": friction * ds.upper_carriage.slew_friction_nm,
                              "upper_carriage.slew_friction_stiffness_nm_rad": stiffness})
    options = ReplayOptions(backend="mujoco", hydraulics=hydraulics)
    objective = ReplayObjective(ds, (log_path,), options, terms=("fid", "gain", "decay"))
    recorded = objective.recorded()[0]
    recorded_moved = carriage_rms_mrad(recorded.log.columns, recorded.segment)
    if mode == "operator's valve":
        sim = replay_controlled(ds, recorded.log, None, options).columns
    else:
        if mode == "held at rest":
            recorded = dataclasses.replace(recorded, log=hold_at_rest(recorded.log, recorded.segment))
        sim = objective.simulate(ds, recorded).columns
    fid, swing = objective.score(sim, recorded)
    return job, fid.fid, swing.rows(), carriage_rms_mrad(sim, recorded.segment), recorded_moved


def _f(v, spec):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit", default="sample-02-slew90-L12", choices=NAMES)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ring-friction", type=float, default=1.7, help="times the datasheet's slew friction")
    ap.add_argument("--ring-stiffness", type=float, default=1e9, help="N.m/rad, the sticking ring's")
    ap.add_argument("--hydraulics", nargs="+", default=["none", "slew"])
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="swing-at-rest-"))
    fit = calibrate(SAMPLES / f"{args.fit}.toml", [SAMPLES / f"{args.fit}.csv"], out, workers=args.workers)
    ds = load_datasheet(fit.datasheet_path)
    fitted_log = read_log(SAMPLES / f"{args.fit}.csv").columns
    model = mechanical_model(ds, float(fitted_log["cable_length"][0]))
    luff0 = float(fitted_log["luff_angle"][0])
    slew_gains, _ = tracking_gains_for(ds, model, luff0, ReplayOptions().tracking_bandwidth_hz, "none")
    sd = ds.slew_drive
    k_oil = 2 * sd.bulk_modulus_pa * (sd.motors * sd.motor_displacement_m3 * sd.gear_ratio / (2 * math.pi)) ** 2 \
        * sd.mech_efficiency / sd.line_volume_m3
    print(f"fitted to {args.fit}: {', '.join(f'{k.split(chr(46))[-1]} {v:.4g}' for k, v in fit.parameters.items())}")
    print(f"holding stiffness: ideal drive's PD kp {slew_gains.kp:.3g} N.m/rad, locked oil column {k_oil:.3g} N.m/rad"
          f" (ratio {slew_gains.kp / k_oil:.1f})\n")
    jobs = [(str(fit.datasheet_path), str(SAMPLES / f"{n}.csv"), hyd, ring, mode, args.ring_friction,
             args.ring_stiffness)
            for hyd, modes in [*((h, ("tracked", "held at rest")) for h in args.hydraulics),
                               ("full", ("operator's valve",))]
            for ring in ("sliding", "sticking") for n in NAMES for mode in modes]
    print("| hydraulics | ring | log | replay | FID | tang. f error | tang. ζ sim÷rec | tang. pressure/m sim÷rec | "
          "radial ζ sim (rec) | carriage RMS sim (rec) [mrad] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with ProcessPoolExecutor(args.workers) as ex:
        for job, fid, swing, moved, recorded_moved in ex.map(run, jobs):
            _, log, hyd, ring, mode, _, _ = job
            tang, rad = swing["tangential"], swing.get("radial", {})
            f_err = None if tang["f_sim_hz"] is None else (tang["f_sim_hz"] / tang["f_real_hz"] - 1) * 100
            z = None if tang["zeta_sim"] is None else tang["zeta_sim"] / tang["zeta_real"]
            print(f"| {hyd} | {ring} | {Path(log).stem} | {mode} | {fid:.4f} | "
                  f"{_f(f_err, '+.2f')} % | {_f(z, '.2f')} | {_f(tang['gain_ratio'], '.2f')} | "
                  f"{_f(rad.get('zeta_sim'), '+.4f')} ({_f(rad.get('zeta_real'), '+.4f')}) | "
                  f"{moved:.3f} ({recorded_moved:.3f}) |", flush=True)


if __name__ == "__main__":
    main()
