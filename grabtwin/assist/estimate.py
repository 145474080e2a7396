"""The soft sensor over a whole log (``grabtwin estimate``), and how far it is
from the grab's own sensors where a log has them.

``estimate_log`` feeds the log's rows to a SwingEstimator one at a time, as
the machine would send them: what an estimate at time t sees is the log up
to t. It never hands the estimator a ``grab_*`` column.

``swing_errors`` compares the estimate with the swing the commissioning
sensors recorded (grab_x/y through the definitions of spec/live-stream.md),
per phase of the log, cut by what the machine measures (the joints and the
operator's levers, as the estimator itself cuts them):

* ``slew``: the joints moving;
* ``converging``: the first swing period after they stop;
* ``free_swing``: from then on until they move again.

Both swings are taken about their rest during the log's first second before
any motion: the recorded grab rests 0.11-0.15 m out from the vertical through
the twin's boom-tip sheave on the samples (a boom deflection the twin does not
model), which the estimator cannot know and which is no part of the swing.
``rest_offset_m`` reports it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import hilbert

from grabtwin.assist.estimator import (
    ESTIMATE_COLUMNS,
    PLANES,
    EstimatorSettings,
    SwingEstimator,
    is_moving,
)
from grabtwin.assist.sensor_commissioning import SensorCommissioning
from grabtwin.io.datasheet import Datasheet
from grabtwin.io.machine_log import MachineLog
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.simulated_log import swing_components
from grabtwin.twin.swing_modes import SwingFrequencyMap

# What the estimator may read of a log: the machine's own measurements.
INPUT_COLUMNS = ("slew_angle", "slew_rate", "luff_angle", "luff_rate", "cable_length", "valve_slew",
                 "valve_luff", "p_slew_a", "p_slew_b", "p_luff_piston")
PHASES = ("slew", "converging", "free_swing")
REST_S = 1.0

# The tolerances (#10): RMS error as a fraction of the recorded
# swing's RMS, and the phase error, per plane and phase.
TOLERANCES = {
    ("tangential", "free_swing"): {"rms_fraction": 0.10, "phase_deg": 10.0},
    ("radial", "free_swing"): {"rms_fraction": 0.20},
    ("tangential", "slew"): {"rms_fraction": 0.25},
}


def degraded_pressures(log: MachineLog, *, noise_pa: float = 2e5, offset_pa: float = 3e5,
                       dropout_fraction: float = 0.05, seed: int = 1) -> MachineLog:
    """The log with its pressures as a worse machine would log them (issue
    #10's robustness case): white noise of ``noise_pa`` on each of the four,
    ``offset_pa`` added to p_slew_a, and ``dropout_fraction`` of each one's
    samples missing (NaN, as the reader gives a dropout)."""
    rng = np.random.default_rng(seed)
    columns = dict(log.columns)
    for name in ("p_slew_a", "p_slew_b", "p_luff_piston", "p_luff_rod"):
        x = np.asarray(columns[name], dtype=float) + rng.normal(0.0, noise_pa, log.n_samples)
        x[rng.random(log.n_samples) < dropout_fraction] = np.nan
        columns[name] = x
    columns["p_slew_a"] = columns["p_slew_a"] + offset_pa
    return dataclasses.replace(log, columns=columns)


def estimate_log(datasheet: Datasheet, log: MachineLog, *, frequency_map: SwingFrequencyMap | None = None,
                 settings: EstimatorSettings = EstimatorSettings(),
                 commissioning: SensorCommissioning | None = None) -> dict[str, np.ndarray]:
    """The estimate at every row of ``log``: ``time`` and ESTIMATE_COLUMNS;
    ``commissioning``: the sensor's (grabtwin.assist.sensor_commissioning)."""
    estimator = SwingEstimator(datasheet, frequency_map, settings, commissioning=commissioning)
    names = [n for n in INPUT_COLUMNS if log.has(n)]
    data = [np.asarray(log[n], dtype=float).tolist() for n in names]
    times = np.asarray(log.time, dtype=float)
    out = np.empty((len(times), len(ESTIMATE_COLUMNS)))
    for i, t in enumerate(times.tolist()):
        out[i] = tuple(estimator.step(t, {n: column[i] for n, column in zip(names, data)}).as_dict().values())
    return {"time": times, **{name: out[:, k] for k, name in enumerate(ESTIMATE_COLUMNS)}}


@dataclass(frozen=True)
class SwingError:
    """The estimate against the recorded swing over one phase of one plane."""

    rms_fraction: float  # RMS of the error / RMS of the recorded swing
    phase_deg: float  # the estimate's phase minus the recorded one's (> 0: ahead)
    amplitude_ratio: float  # RMS of the estimate / RMS of the recorded swing
    rms_m: float
    recorded_rms_m: float
    seconds: float


def _phases(log: MachineLog, settings: EstimatorSettings, frequency_hz: float) -> dict[str, np.ndarray]:
    """Boolean masks of the log's phases, from the joints and levers."""
    t = np.asarray(log.time)
    columns = {n: np.asarray(log[n], dtype=float) for n in INPUT_COLUMNS if log.has(n)}
    slew_rate = columns.get("slew_rate", np.gradient(np.asarray(log["slew_angle"]), t))
    luff_rate = columns.get("luff_rate", np.gradient(np.asarray(log["luff_angle"]), t))
    zeros = np.zeros_like(t)
    moving = np.array([is_moving(settings, s, l, v, w) for s, l, v, w in zip(
        slew_rate.tolist(), luff_rate.tolist(), columns.get("valve_slew", zeros).tolist(),
        columns.get("valve_luff", zeros).tolist())])
    converging = np.zeros_like(moving)
    free = np.zeros_like(moving)
    moved = False
    stop = -math.inf
    for i, (ti, m) in enumerate(zip(t.tolist(), moving.tolist())):
        if m:
            moved = True
            stop = math.inf
            continue
        if stop == math.inf:
            stop = ti
        if moved:
            (converging if ti - stop < 1.0 / frequency_hz else free)[i] = True
    return {"slew": moving, "converging": converging, "free_swing": free}


def _error(estimate: np.ndarray, recorded: np.ndarray, seconds: float) -> SwingError:
    err = estimate - recorded
    rec_rms = float(np.sqrt(np.mean(recorded**2)))
    est_rms = float(np.sqrt(np.mean(estimate**2)))
    rms = float(np.sqrt(np.mean(err**2)))
    # Phase from the analytic signals, weighted by both amplitudes.
    z = np.sum(hilbert(estimate - estimate.mean()) * np.conj(hilbert(recorded - recorded.mean())))
    return SwingError(rms / rec_rms if rec_rms > 0 else math.nan, math.degrees(math.atan2(z.imag, z.real)),
                      est_rms / rec_rms if rec_rms > 0 else math.nan, rms, rec_rms, seconds)


def swing_errors(datasheet: Datasheet, log: MachineLog, estimate: dict[str, np.ndarray],
                 settings: EstimatorSettings = EstimatorSettings()) -> dict:
    """Errors per plane and phase (``SwingError`` as dicts), the rest
    offsets, and which of TOLERANCES hold. Needs grab_x and grab_y."""
    for name in ("grab_x", "grab_y"):
        if not log.has(name):
            raise ValueError(f"{log.source}: no column {name!r}: the estimate's error needs the grab's sensors")
    t = np.asarray(log.time)
    model = mechanical_model(datasheet, float(log["cable_length"][0]))
    recorded = dict(zip(PLANES, swing_components(model, log["slew_angle"], log["luff_angle"],
                                                 log["grab_x"], log["grab_y"])))
    frequency = float(np.median(estimate["est_freq_tangential"]))
    phases = _phases(log, settings, frequency)
    first_move = np.flatnonzero(phases["slew"])
    rest = (t - t[0] < REST_S) & (np.arange(len(t)) < (first_move[0] if first_move.size else len(t)))
    out: dict = {"rest_offset_m": {}, "phases": {}, "tolerances": {}, "passed": True}
    for plane in PLANES:
        rec = np.asarray(recorded[plane], dtype=float)
        est = np.asarray(estimate[f"est_swing_{plane}"], dtype=float)
        rec_rest = float(np.mean(rec[rest])) if rest.any() else 0.0
        est_rest = float(np.mean(est[rest])) if rest.any() else 0.0
        out["rest_offset_m"][plane] = {"recorded": rec_rest, "estimated": est_rest}
        for phase in PHASES:
            mask = phases[phase]
            if mask.sum() < 2:
                continue
            seconds = float(np.sum(np.diff(t)[mask[1:]]))
            e = _error(est[mask] - est_rest, rec[mask] - rec_rest, seconds)
            out["phases"].setdefault(plane, {})[phase] = asdict(e)
    for (plane, phase), limits in TOLERANCES.items():
        got = out["phases"].get(plane, {}).get(phase)
        if got is None:
            continue
        checks = {}
        for key, limit in limits.items():
            value = abs(got[key])
            checks[key] = {"value": value, "limit": limit, "ok": bool(value <= limit)}
            out["passed"] &= checks[key]["ok"]
        out["tolerances"][f"{plane}.{phase}"] = checks
    return out
