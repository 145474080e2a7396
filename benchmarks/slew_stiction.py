"""What the recorded Δp_slew does while the carriage stands and the grab swings.

Issue #12 finds the twin's Δp_slew per metre of tangential grab swing 1.6-2.3x
the recorded one. This looks at the recordings only: for each log with
commissioning sensors, from 4 s after the operator's last slew command to the
end, the recorded Δp_slew (15-sample moving mean) against what the twin's
linear model says the swing alone makes, ``a x`` (grabtwin.assist.estimator.
SlewLoad, x the recorded grab's tangential swing), fitted three ways, each
with a free offset (the pressure locked in at the stop):

* scale: ``k a x``;
* dead zone at full scale: ``dz(a x, F)`` with ``dz(y, F) = sign(y) max(|y| - F, 0)``;
* dead zone and scale: ``k dz(a x, F)``.

A dead zone is what a slew ring that sticks does to the pressure: while the
carriage stands, the ring's friction takes the swing's torque up to its
breakaway value and the oil, whose volume does not change, keeps its
pressure. Prints F against the datasheet's slew friction in bar at the
motors, and each fit's RMS residual; and, for contrast, the scale while the
carriage slews (over half its top rate) and the ring slides, Δp_slew less
the carriage's own load (its inertia and friction, SlewLoad.drive_pa)
against the same ``a x``. Last, the ring's own torque while the carriage
stands, Δp_slew less ``a x`` and the carriage's inertia at the slew angle's
small motion (band-passed 0.03-1 Hz): its level where the motion is in the
middle of its swing (the median of its magnitude there) and the motion's
amplitude. A ring sliding back and forth at its friction draws a rectangle
against the angle (``--plot``).

    python benchmarks/slew_stiction.py [LOG.csv ...]   # default: the bundled samples
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt

from grabtwin.assist.estimator import slew_load
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.simulated_log import swing_components

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
AFTER_STOP_S = 4.0  # past the stop's own transient (the ramp, the oil column)
SMOOTHING = 15  # samples of the moving mean on Δp_slew (0.15 s at 100 Hz, well under a swing period)


def dead_zone(y: np.ndarray, width: float) -> np.ndarray:
    return np.sign(y) * np.maximum(np.abs(y) - width, 0.0)


def analyse(path: Path) -> dict[str, float]:
    ds = load_datasheet(path.with_suffix(".toml"))
    log = read_log(path)
    t = log.time
    cable = float(log["cable_length"][0])
    model = mechanical_model(ds, cable)
    luff = float(np.median(log["luff_angle"]))
    tangential, _ = swing_components(model, log["slew_angle"], log["luff_angle"], log["grab_x"], log["grab_y"])
    load = slew_load(ds, model, luff, cable)
    swing = load.gain_pa_per_m * tangential
    dp = uniform_filter1d(log["p_slew_a"] - log["p_slew_b"], SMOOTHING)
    stop = float(t[np.nonzero(np.abs(log["valve_slew"]) > 0.01)[0][-1]])
    keep = t > stop + AFTER_STOP_S

    def rms(fit) -> float:
        return float(np.sqrt(np.mean(fit.fun**2)))

    y, s = dp[keep], swing[keep]
    scale = least_squares(lambda p: p[0] * s + p[1] - y, [0.5, 0.0])
    zone = least_squares(lambda p: dead_zone(s, p[0]) + p[1] - y, [10e5, 0.0])
    both = least_squares(lambda p: p[2] * dead_zone(s, p[0]) + p[1] - y, [10e5, 0.0, 1.0])

    # While the carriage slews the ring slides: Δp less the carriage's own
    # load (inertia at the measured acceleration, friction at the measured
    # rate) against the same a x.
    rate = log.rate("slew_angle")
    moving = np.abs(rate) > 0.5 * np.max(np.abs(rate))
    acceleration = np.gradient(rate, t)
    drive = np.array([load.drive_pa(r, a) for r, a in zip(rate[moving], acceleration[moving])])
    sliding = least_squares(lambda p: p[0] * swing[moving] + p[1] - (dp[moving] - drive), [1.0, 0.0])
    # The ring's own torque while the carriage stands: Δp less the swing's
    # and the carriage's inertia, against the slew angle's small motion (band-
    # passed around the swing, 0.03-1 Hz). A ring that slides back and forth
    # at its friction draws a rectangle: its level is the friction.
    band = butter(2, [0.03, 1.0], btype="band", fs=1.0 / log.sample_period_s, output="sos")
    turn = sosfiltfilt(band, log["slew_angle"][keep])
    turn_acc = np.gradient(np.gradient(turn, t[keep]), t[keep])
    ring = uniform_filter1d(dp[keep] - s - load.inertia_pa_per_rad_s2 * turn_acc, 25)
    ring -= np.mean(ring)
    middle = np.abs(turn) < 0.5 * np.max(np.abs(turn))
    fits = {"turn": turn, "ring": ring, "time": t[keep], "recorded": y, "dead zone": both.x[2] * dead_zone(s, both.x[0]) + both.x[1],
            "scale": scale.x[0] * s + scale.x[1]}
    return {"fits": fits, "turn_amplitude": float(np.max(np.abs(turn))),
            "ring_level": float(np.median(np.abs(ring[middle]))), "moving_k": sliding.x[0], "moving_rms": rms(sliding), "moving_swing": float(np.std(swing[moving])),
            "cable": cable, "a": load.gain_pa_per_m, "friction": load.friction_nm / load.torque_per_pa,
            "signal": float(np.std(y)), "swing": float(np.std(s)),
            "k": scale.x[0], "k_rms": rms(scale), "F0": zone.x[0], "F0_rms": rms(zone),
            "F": both.x[0], "kF": both.x[2], "F_rms": rms(both)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="*", type=Path, default=sorted(SAMPLES.glob("sample-*.csv")))
    ap.add_argument("--plot", type=Path, default=None, help="write the first 20 s of each fit to this PNG")
    args = ap.parse_args()
    results = [(path, analyse(path)) for path in args.logs]
    print("| log | cable [m] | a [bar/m] | slew friction [bar] | Δp std [bar] | a x std [bar] "
          "| scale k (RMS) | dead zone F at k = 1 (RMS) | dead zone F, k (RMS) | slewing: a x std, scale k (RMS) "
          "| turn ± [mrad] | ring ± [bar] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    bar = 1e-5
    for path, r in results:
        print(f"| {path.stem} | {r['cable']:g} | {r['a'] * bar:.1f} | {r['friction'] * bar:.1f} | "
              f"{r['signal'] * bar:.1f} | {r['swing'] * bar:.1f} | {r['k']:.2f} ({r['k_rms'] * bar:.2f}) | "
              f"{r['F0'] * bar:.1f} ({r['F0_rms'] * bar:.2f}) | {r['F'] * bar:.1f}, {r['kF']:.2f} "
              f"({r['F_rms'] * bar:.2f}) | {r['moving_swing'] * bar:.1f}, {r['moving_k']:.2f} "
              f"({r['moving_rms'] * bar:.2f}) | {r['turn_amplitude'] * 1e3:.2f} | {r['ring_level'] * bar:.1f} |")


    if args.plot is not None:
        _plot(args.plot, results)


def _plot(path: Path, results) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(14, 3 * len(results)), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1]})
    for (ax, loop), (log, r) in zip(axes, results):
        f = r["fits"]
        loop.plot(f["turn"] * 1e3, f["ring"] * 1e-5, lw=0.5)
        loop.set_xlabel("slew angle, band-passed [mrad]", fontsize=8)
        loop.set_ylabel("Δp − a x − J θ'' [bar]", fontsize=8)
        loop.grid(alpha=0.3)
        first = f["time"] < f["time"][0] + 20.0
        for name in ("recorded", "dead zone", "scale"):
            ax.plot(f["time"][first], f[name][first] * 1e-5, label=name)
        ax.set_title(log.stem, fontsize=9)
        ax.set_ylabel("Δp_slew [bar]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


if __name__ == "__main__":
    main()
