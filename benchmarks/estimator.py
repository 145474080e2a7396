"""The soft sensor (grabtwin.assist.estimator): its cost per sample, and its
error against the commissioning sensors on logs its twin was not fitted to.

    python benchmarks/estimator.py [--repeats 5] [--out out/bench-estimator] [--plot docs/images/estimate.png]

1. Cost: the estimator stepped over sample-02 (9001 samples at 100 Hz),
   --repeats times; the median wall time per sample [us].
2. Error: the twin calibrated (the README's main job's defaults) on one
   sample and on each pair, the estimate of every other sample checked
   against its grab sensors (grabtwin.assist.estimate.swing_errors: RMS error
   as a fraction of the recorded swing's RMS, phase error, free swing and
   slew); without commissioning, then commissioned on the logs it was
   fitted to (grabtwin.assist.sensor_commissioning). The calibrations are
   kept in --out and resumed on a rerun.
3. The ballpark datasheet, not calibrated, commissioned on one sample, the
   others estimated.
4. Robustness: 2 bar of white noise on every pressure, a 3 bar offset on
   p_slew_a and 5 % dropouts.
5. A cable length 10 % off (the commissioning engineer's most common
   mistake): the log's cable_length scaled by 1.1.
6. The plot for the README: sample-02 estimated with the twin fitted to and
   commissioned on sample-01, against the recorded swing.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from grabtwin.assist.estimate import degraded_pressures, estimate_log, swing_errors
from grabtwin.assist.estimator import SwingEstimator
from grabtwin.assist.sensor_commissioning import commission_sensor
from grabtwin.calibrate.api import calibrate
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "grabtwin" / "data" / "sample"
NAMES = ("sample-01-slew90-L05", "sample-02-slew90-L12", "sample-03-luff-slew-L08")


def cost_us(ds, log, repeats: int) -> float:
    names = [n for n in log.columns if not n.startswith("grab_") and n != "time"]
    rows = [{n: float(log[n][i]) for n in names} for i in range(log.n_samples)]
    times = log.time.tolist()
    out = []
    for _ in range(repeats):
        estimator = SwingEstimator(ds)
        estimator.step(times[0], rows[0])  # the map is built at the first sample; not per-sample cost
        t0 = time.perf_counter()
        for t, row in zip(times[1:], rows[1:]):
            estimator.step(t, row)
        out.append((time.perf_counter() - t0) / (len(times) - 1) * 1e6)
    return statistics.median(out)


def row(label, e):
    p = e["phases"]
    t, r = p["tangential"], p["radial"]
    return (f"| {label} | {100 * t['free_swing']['rms_fraction']:.1f} % | {t['free_swing']['phase_deg']:+.1f}° | "
            f"{t['free_swing']['amplitude_ratio']:.2f} | {100 * t['slew']['rms_fraction']:.1f} % | "
            f"{100 * t['converging']['rms_fraction']:.1f} % | {100 * r['free_swing']['rms_fraction']:.1f} % | "
            f"{r['free_swing']['phase_deg']:+.1f}° | {'yes' if e['passed'] else 'no'} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "bench-estimator")
    parser.add_argument("--plot", type=Path, default=None)
    args = parser.parse_args()
    logs = {n: read_log(SAMPLES / f"{n}.csv") for n in NAMES}

    ds01 = None
    fits = {}
    for fitted in [(n,) for n in NAMES] + [tuple(n for n in NAMES if n != left) for left in NAMES]:
        tag = "+".join(n[7:9] for n in fitted)
        result = calibrate(SAMPLES / f"{fitted[0]}.toml", [SAMPLES / f"{n}.csv" for n in fitted],
                           args.out / f"fit-{tag}", workers=2)
        fits[fitted] = load_datasheet(result.datasheet_path)
        if fitted == (NAMES[0],):
            ds01 = fits[fitted]
    print(f"estimator cost: {cost_us(ds01, logs[NAMES[1]], args.repeats):.1f} us per sample "
          f"(median of {args.repeats}, sample-02, 9001 samples)\n")

    header = ("| fitted on → estimated | tang. free RMS | phase | amplitude | tang. slew | tang. 1st period "
              "| radial free RMS | phase | issue's tolerances |\n|---|---|---|---|---|---|---|---|---|")
    commissioned = {fitted: commission_sensor(ds, [logs[n] for n in fitted]) for fitted, ds in fits.items()}
    for title, use in (("not commissioned", False), ("commissioned on the logs fitted to", True)):
        print(f"\n{title}:\n" + header)
        for fitted, ds in fits.items():
            for name, log in logs.items():
                if name in fitted:
                    continue
                label = f"{'+'.join(n[7:9] for n in fitted)} → {name[7:9]}"
                c = commissioned[fitted] if use else None
                print(row(label, swing_errors(ds, log, estimate_log(ds, log, commissioning=c))))
    print("\nthe commissioning (swing length per plane, m):")
    for fitted, c in commissioned.items():
        print(f"  {'+'.join(n[7:9] for n in fitted)}: {c.summary()}")
    ballpark = load_datasheet(SAMPLES / f"{NAMES[0]}.toml")
    print("\nthe ballpark datasheet, not calibrated, commissioned on one log:\n"
          "| commissioned on → estimated | tang. free RMS | phase | amplitude | tang. slew | tang. 1st period "
          "| radial free RMS | phase | issue's tolerances | swing length |\n|---|---|---|---|---|---|---|---|---|---|")
    for one in NAMES:
        c = commission_sensor(ballpark, [logs[one]])
        for name, log in logs.items():
            if name != one:
                e = swing_errors(ballpark, log, estimate_log(ballpark, log, commissioning=c))
                print(row(f"{one[7:9]} → {name[7:9]}", e) + f" {c.summary()} |")
    c01 = commissioned[(NAMES[0],)]
    print("\nwith 2 bar noise, 3 bar offset on p_slew_a, 5 % dropouts (fitted on 01; not commissioned, "
          "commissioned):\n" + header)
    for name in NAMES[1:]:
        bad = degraded_pressures(logs[name])
        for c in (None, c01):
            print(row(f"01 → {name[7:9]}", swing_errors(ds01, bad, estimate_log(ds01, bad, commissioning=c))))
    print("\ncable length entered 10 % long (fitted on 01; not commissioned, commissioned with the right "
          "length):\n" + header)
    for name in NAMES[1:]:
        log = logs[name]
        wrong = dataclasses.replace(log, columns={**log.columns, "cable_length": log["cable_length"] * 1.1})
        for c in (None, c01):
            est = estimate_log(ds01, wrong, commissioning=c)
            e = swing_errors(ds01, log, est)
            print(row(f"01 → {name[7:9]}", e) + f" f_t {np.median(est['est_freq_tangential']):.4f} Hz")

    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from grabtwin.model.parameters import mechanical_model
        from grabtwin.twin.simulated_log import swing_components

        log = logs[NAMES[1]]
        est = estimate_log(ds01, log, commissioning=commissioned[(NAMES[0],)])
        model = mechanical_model(ds01, float(log["cable_length"][0]))
        rec = swing_components(model, log["slew_angle"], log["luff_angle"], log["grab_x"], log["grab_y"])
        rest = log.time < log.time[0] + 1.0
        fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
        for ax, plane, r in zip(axes, ("tangential", "radial"), rec):
            ax.plot(log.time, r - np.mean(r[rest]), color="0.6", lw=2.5, label="recorded (grab sensors)")
            ax.plot(log.time, est[f"est_swing_{plane}"], color="C3", lw=1.0, label="estimated (pressures, joints)")
            ax.set_ylabel(f"swing {plane} [m]")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right")
        axes[0].set_title("sample-02 (12 m) estimated with the twin fitted to and commissioned on sample-01 (5 m)")
        axes[1].set_xlabel("time [s]")
        fig.tight_layout()
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=90)
        print(f"\nwrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
