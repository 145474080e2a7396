"""The swing modes over the operating range, measured on the twin's own free
swing: what ``grabtwin modes`` writes.

For each grid point (paid-out cable length x luff angle) and each mode of
grabtwin.twin.swing_modes.MODES (tangential and radial, first and second
swing mode), the twin on each engine is built at that length, its drives
opened at that luff angle as the replay opens them (grabtwin.twin.replay.
open_drives: ideal drives, or the FMU drives with ``hydraulics full``), the
grab started from rest in that mode's linear shape (so that, to the start's
zero velocities, that mode alone rings), stepped through the one stepping
core (its C loop with ideal drives) with the references held, and fitted
(grabtwin.validation.fit) for the frequency, the damping ratio and the
amplitude of the two logged pressures per metre of the grab CoM's swing.

Which values the map holds
--------------------------
The rows of modes.csv are the engines' measured values, not the linear
model's: the map is meant to say what the twin does, and with ``hydraulics
full`` the linear model (which takes the FMU drives' PID as an ideal
actuator) misses the radial second mode by 1.2 % at 5 m and 2.6 % at 1 m
(tests/test_modes.py); with ideal drives the two agree to 5.7e-5 and either
would do. The linear model gives each run its start (the mode's shape), the
fit its seeds, the check (modes.json: per backend the largest deviation
between the linear model and the free swing over the grid, per mode and
quantity) and the reference the interpolation error is measured against.
The ``backend`` column says which engine's free swing a row measured; with
both engines modes.json also has the largest deviation between them.

The cross-plane pressure (a tangential mode in the luff pressure, a radial
one in Δp_slew) is measured too: a radial mode leaves Δp_slew at exactly
zero, a tangential one leaves at most 1.7e-3 of its Δp_slew gain in the luff
pressure (sample machine, default grid; second-order traces), as the
machine's mirror symmetry says for small motion
(grabtwin.twin.swing_modes.in_plane_gain); modes.json records the largest
cross-plane gain relative to the in-plane one. With ``hydraulics full`` the
luff piston gain is the FMU's own, 3 to 6 times below what the ideal-drive
conversion of the effort gives (not explained further here).

Deviations: frequencies and pressure gains relative (f_linear / f_free - 1),
damping ratios absolute.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize

from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import ModelOptions
from grabtwin.model.urdf import HOOK, LUFF, SLEW, STRETCH, rope_joint_names
from grabtwin.twin.swing_modes import (
    MODES,
    QUANTITIES,
    TABLE_COLUMNS,
    TABLE_CSV,
    TABLE_JSON,
    TABLE_PARQUET,
    TWO_PI,
    MapOrigin,
    SwingFrequencyMap,
    in_plane_gain,
    measure_interpolation_error,
    mode_plane_order,
    plane_system,
    rebuilt_mode_values,
    _state_matrix,
)

BACKEND_CHOICES = ("pybullet", "mujoco", "both")
HYDRAULICS_CHOICES = ("none", "full")
TIMESTEP_S = 2e-3
# The largest rope or grab angle of the start: small enough that the
# amplitude's own frequency shift (-theta^2 / 16 for a pendulum) stays near
# 1e-6 (tests/test_swing_modes.py measured 4e-5 slow at 0.01 rad).
AMPLITUDE_RAD = 0.003
# Fitted from SKIP_S on, when the drive modes the start excites (damping
# ratios 0.4-0.8 at 0.6-2 Hz) have died down, over PERIODS periods of the mode
# (as tests/test_swing_modes.py; the fit also carries every other mode the
# linear model says is still ringing, so the window's choice moves the first
# modes' frequency by < 4e-6). A heavily damped second mode still gets its
# PERIODS periods: its run is short.
SKIP_S = 1.0
PERIODS = 3.0
# Recorded every 10 steps (50 Hz): the fastest mode fitted is the ropes'
# bounce, 5-18 Hz on the sample machine.
SAMPLE_EVERY = 10
# A mode of the plane goes into the fit when the linear model has it at more
# than this fraction of the fitted mode's amplitude at the window's start, in
# the grab's swing or in the pressure.
SEED_FRACTION = 1e-4
# Default grid: log-spaced lengths (the map interpolates over log L) and
# evenly spaced luff angles over the datasheet's ranges.
DEFAULT_CABLE_POINTS = 12
DEFAULT_LUFF_POINTS = 5


# -- the grid ---------------------------------------------------------------------

@dataclass(frozen=True)
class Axis:
    """MIN:MAX:N of one grid axis, SI (m; rad for the luff)."""

    low: float
    high: float
    points: int

    def values(self, *, log: bool) -> tuple[float, ...]:
        if self.points == 1:
            return (float(self.low),)
        x = np.exp(np.linspace(math.log(self.low), math.log(self.high), self.points)) if log else \
            np.linspace(self.low, self.high, self.points)
        x[0], x[-1] = self.low, self.high  # the ends as given, not as exp(log()) rounds them
        return tuple(x.tolist())


def parse_axis(text: str, *, option: str, unit: str, scale: float = 1.0) -> Axis:
    """``MIN:MAX:N`` (N >= 1; MIN < MAX unless N is 1, then MIN = MAX) in
    ``unit``, times ``scale`` into SI. ValueError names the option and the
    problem."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"{option} {text!r}: expected MIN:MAX:N ({unit}), e.g. 5:40:6")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"{option} {text!r}: MIN and MAX must be numbers ({unit})") from None
    try:
        n = int(parts[2])
    except ValueError:
        raise ValueError(f"{option} {text!r}: N must be an integer (got {parts[2]!r})") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"{option} {text!r}: MIN and MAX must be finite")
    if n < 1:
        raise ValueError(f"{option} {text!r}: N must be >= 1 (got {n})")
    if n == 1 and low != high:
        raise ValueError(f"{option} {text!r}: one point needs MIN = MAX")
    if n > 1 and not low < high:
        raise ValueError(f"{option} {text!r}: MIN must be below MAX")
    return Axis(low * scale, high * scale, n)


def check_grid(ds: Datasheet, cable: Axis, luff: Axis, *, cable_option: str = "cable",
               luff_option: str = "luff") -> None:
    """The grid inside the machine's ranges: the datasheet's cable range and
    luff range (the mast cylinders cannot stroke beyond their ends, and the
    replay refuses a log outside them)."""
    c, b = ds.cable, ds.boom
    if cable.low < c.length_min_m or cable.high > c.length_max_m:
        raise ValueError(f"{cable_option} {cable.low:g}..{cable.high:g} m: outside the datasheet's "
                         f"[cable] length_min_m..length_max_m = {c.length_min_m:g}..{c.length_max_m:g} m")
    lo, hi = math.radians(b.luff_min_deg), math.radians(b.luff_max_deg)
    if luff.low < lo - 1e-12 or luff.high > hi + 1e-12:
        raise ValueError(f"{luff_option} {math.degrees(luff.low):g}..{math.degrees(luff.high):g} deg: outside "
                         f"the datasheet's [boom] luff_min_deg..luff_max_deg = {b.luff_min_deg:g}.."
                         f"{b.luff_max_deg:g} deg")


def default_axes(ds: Datasheet) -> tuple[Axis, Axis]:
    return (Axis(ds.cable.length_min_m, ds.cable.length_max_m, DEFAULT_CABLE_POINTS),
            Axis(math.radians(ds.boom.luff_min_deg), math.radians(ds.boom.luff_max_deg), DEFAULT_LUFF_POINTS))


# -- one free swing -------------------------------------------------------------------

@dataclass(frozen=True)
class FreeSwingFit:
    """One mode fitted on one free swing. Gains per metre of the grab CoM's
    horizontal swing amplitude; ``grab_amplitude_m`` the swing's amplitude
    at the window's start."""

    freq_hz: float
    damping_ratio: float
    dp_slew_pa_per_m: float
    p_luff_piston_pa_per_m: float
    grab_amplitude_m: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.freq_hz, self.damping_ratio, self.dp_slew_pa_per_m, self.p_luff_piston_pa_per_m)


class _Held:
    """References of a machine standing still: slew 0, the luff angle, the
    built rope (grabtwin.twin.core.Reference)."""

    def __init__(self, luff_rad: float, cable_length_m: float):
        self._luff, self._cable = luff_rad, cable_length_m

    def start(self) -> tuple[float, float, float, float]:
        return 0.0, 0.0, self._luff, 0.0

    def steps(self, i0: int, i1: int) -> np.ndarray:
        out = np.zeros((i1 - i0, 5))
        out[:, 2], out[:, 4] = self._luff, self._cable
        return out


def _about(axis: int, angle: float) -> tuple[float, float, float, float]:
    q = [math.cos(0.5 * angle), 0.0, 0.0, 0.0]
    q[1 + axis] = math.sin(0.5 * angle)
    return tuple(q)


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def _start_in_shape(twin, luff_rad: float, plane: str, q0: np.ndarray, coordinates: Sequence[str]) -> None:
    """The twin at rest with the coordinates of one plane's linear model
    displaced by ``q0`` (absolute link angles, the joint, the stretch).

    The linear model's link angles are absolute and move the body below
    along +y (tangential: a turn about x) or +x (radial: a turn about -y);
    the spherical joints hold each link relative to the one above it, the
    first relative to the boom (turned back by the luff angle, as
    Twin.place hangs the rope plumb)."""
    model = twin.model
    by_name = dict(zip(coordinates, q0.tolist()))
    links = [by_name[f"rope_{j}"] for j in range(model.segments)] + [by_name["grab"]]
    axis, sign = (0, 1.0) if plane == "tangential" else (1, -1.0)
    quats, above = {}, 0.0
    for k, name in enumerate(rope_joint_names(model) + [HOOK]):
        rel = _about(axis, sign * (links[k] - above))
        quats[name] = _quat_mul(_about(1, luff_rad), rel) if k == 0 else rel
        above = links[k]
    # A bending boom's hinge starts straight: its share of a swing mode is
    # ~3 % of the rope's angle (2.8e-2 on the calibrated sample at 5-40 m),
    # and the boom's own mode (1.4-1.7 Hz) that excites is fitted apart
    # (linear against free swing within 1.4e-5).
    stretch = twin.stretch_rest_m + model.static_stretch_m() + by_name.get("rope_stretch", 0.0)
    q = {SLEW: by_name.get("slew", 0.0), LUFF: luff_rad + by_name.get("luff", 0.0), STRETCH: stretch}
    twin.backend.set_state(q, dict.fromkeys(q, 0.0), quats)
    twin.unload_ring(q[SLEW])


def _start_and_seeds(system, mode, q0: np.ndarray, skip_s: float,
                     pressure_row: np.ndarray) -> list[float]:
    """Frequencies of the modes the start excites, the fitted one first:
    the start's state (q0, zero rates, the integrator at 0) in the linear
    model's modal coordinates, each mode's amplitude at ``skip_s`` in the
    grab's swing and in the drive's effort, kept above SEED_FRACTION of the
    fitted mode's."""
    a = _state_matrix(system)
    lam, vec = np.linalg.eig(a)
    s0 = np.zeros(a.shape[0])
    s0[:len(q0)] = q0
    c = np.linalg.solve(vec, s0)
    n = len(system.coordinates)
    grab = np.abs((system.grab_row @ vec[:n]) * c) * np.exp(lam.real * skip_s)
    effort = np.abs((pressure_row @ vec) * c) * np.exp(lam.real * skip_s)
    target = TWO_PI * complex(-mode.damping_ratio * mode.natural_freq_hz, mode.freq_hz)
    main = int(np.argmin(np.abs(lam - target)))
    seeds = [mode.freq_hz]
    for k in np.nonzero(lam.imag > 1e-9 * np.abs(lam))[0]:
        if k == main:
            continue
        strong = grab[k] > SEED_FRACTION * grab[main] or effort[k] > SEED_FRACTION * effort[main]
        f = lam[k].imag / TWO_PI
        if strong and f < 0.2 / (SAMPLE_EVERY * TIMESTEP_S):
            seeds.append(float(f))
    return seeds


def _damped_basis(t: np.ndarray, poles: Sequence[tuple[float, float]]) -> np.ndarray:
    """Columns: 1, t, then e^-st cos, e^-st sin per (f, s)."""
    cols = [np.ones_like(t), t]
    for f, s in poles:
        e = np.exp(-s * t)
        cols += [e * np.cos(TWO_PI * f * t), e * np.sin(TWO_PI * f * t)]
    return np.column_stack(cols)


def amplitude_at_pole(t: np.ndarray, x: np.ndarray, pole: tuple[float, float],
                      others: Sequence[tuple[float, float]]) -> float:
    """Amplitude at t[0] of the component of ``x`` at the damped pole
    ``pole`` = (frequency, decay), held as the grab's fit found it (the
    pressure is a linear function of the same state: it rings at the same
    poles), beside a drift (constant and slope) and the ``others``, which
    are refined on ``x`` itself (a drive mode shows far more in the
    pressure than in the grab's swing, whose fit placed it) within 10 % of
    their frequency (variable projection: the amplitudes solved for each
    trial of the poles). Poles within 2 % of ``pole``'s frequency are left
    out: the two columns would trade amplitude."""
    t = np.asarray(t, float) - t[0]
    x = np.asarray(x, float)
    scale = max(float(np.max(np.abs(x - x.mean()))), 1e-300)
    f0 = pole[0]
    # (A fit can leave a pole it had no use for at zero or negative frequency.)
    kept = [(f, max(s, 0.0)) for f, s in others if f > 0.0 and abs(f - f0) > 0.02 * f0]

    def solve(p):
        basis = _damped_basis(t, [pole, *zip(p[0::2], p[1::2])])
        coef, *_ = np.linalg.lstsq(basis, x / scale, rcond=None)
        return basis, coef

    def residual(p):
        basis, coef = solve(p)
        return basis @ coef - x / scale

    p0 = np.array([v for fs in kept for v in fs], dtype=float)
    if len(p0):
        lo = np.array([v for f, s in kept for v in (max(0.9 * f, f0 * 1.02 if f > f0 else 0.0), 0.0)])
        hi = np.array([v for f, s in kept for v in (min(1.1 * f, f0 * 0.98 if f < f0 else np.inf), np.inf)])
        p0 = np.clip(p0, lo, np.where(np.isfinite(hi), hi, p0 + 1.0))
        with np.errstate(over="ignore", invalid="ignore"):
            p0 = optimize.least_squares(residual, p0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12).x
    _, coef = solve(p0)
    return float(math.hypot(coef[2], coef[3]) * scale)


def _run(datasheet, options, cable_length_m, luff_rad, times, start) -> dict[str, np.ndarray]:
    """The twin held still at this point from ``start`` = (plane, q0,
    coordinates) (None: plumb), recorded at ``times``: machine-log columns."""
    from grabtwin.twin.core import SteppingCore
    from grabtwin.twin.machine import Twin
    from grabtwin.twin.replay import open_drives
    from grabtwin.twin.simulated_log import simulated_columns

    with Twin(datasheet, cable_length_m, backend=options.backend, timestep_s=TIMESTEP_S,
              options=options.model) as twin:
        twin.place(0.0, luff_rad)
        if start is not None:
            _start_in_shape(twin, luff_rad, *start)
        slew, luff = open_drives(datasheet, twin.model, options, luff_rad, 0.0, pressures={})
        core = SteppingCore(twin, slew, luff, _Held(luff_rad, cable_length_m))
        try:
            # In chunks: the divergence check runs between them.
            frames = [core.advance(times[k:k + 2000]) for k in range(0, len(times), 2000)]
            core.check()
        finally:
            core.close()
    rows = {name: np.concatenate([f.columns[name] for f in frames]) for name in frames[0].columns}
    return simulated_columns(datasheet, rows, slew_hydraulic=slew.hydraulic, luff_hydraulic=luff.hydraulic)


def free_swing(datasheet: Datasheet, cable_length_m: float, luff_rad: float, mode: str, *, backend: str,
               hydraulics: str = "none", tracking_bandwidth_hz: float = 1.0,
               model_options: ModelOptions | None = None, amplitude_rad: float = AMPLITUDE_RAD,
               fmu_cache_dir: Path | None = None) -> FreeSwingFit:
    """The twin's free swing in one mode at one point (module docstring):
    fitted frequency, damping ratio (-Re(lambda) / |lambda|, as the linear
    model's) and pressure amplitudes per metre of grab swing."""
    from grabtwin.twin.replay import ReplayOptions
    from grabtwin.validation.fit import fit_damped_modes

    plane, order = mode_plane_order(mode)
    options = ReplayOptions(backend=backend, timestep_s=TIMESTEP_S, model=model_options or ModelOptions(),
                            tracking_bandwidth_hz=tracking_bandwidth_hz, hydraulics=hydraulics,
                            fmu_cache_dir=fmu_cache_dir)
    found: list = []
    rebuilt_mode_values(datasheet, cable_length_m, luff_rad, hydraulics=hydraulics,
                        tracking_bandwidth_hz=tracking_bandwidth_hz, model_options=options.model, modes_out=found)
    model, drives, modes = found[0]
    linear = modes.of(plane)[order - 1]
    system = plane_system(model, plane, luff_rad, cable_length_m, drives=drives)
    shape = np.real(np.array(linear.shape))
    angles = [k for k, kind in enumerate(system.kinds) if kind == "swing"]
    q0 = shape * (amplitude_rad / float(np.max(np.abs(shape[angles]))))
    gains = drives.luff if plane == "radial" else drives.slew
    n = len(system.coordinates)
    effort_row = np.zeros(2 * n + 1)
    effort_row[0], effort_row[n], effort_row[2 * n] = -gains.kp, -gains.kd, 1.0
    seeds = _start_and_seeds(system, linear, q0, SKIP_S, effort_row)
    duration = SKIP_S + PERIODS / linear.freq_hz
    times = np.arange(0, round(duration / TIMESTEP_S) + 1, SAMPLE_EVERY) * TIMESTEP_S
    cols = _run(datasheet, options, cable_length_m, luff_rad, times, (plane, q0, system.coordinates))
    if hydraulics != "none":
        # The FMU drives settle from their start over tens of seconds (the
        # luff pressure by ~10 bar over a 40 s run, against the swing's
        # fraction of a bar): the same twin left still settles the same, to
        # first order, and its pressures are taken off.
        still = _run(datasheet, options, cable_length_m, luff_rad, times, None)
        for c in ("p_slew_a", "p_slew_b", "p_luff_piston"):
            cols[c] = cols[c] - still[c]
    keep = times >= SKIP_S
    t = times[keep]
    swing = cols["grab_y" if plane == "tangential" else "grab_x"][keep]
    with np.errstate(over="ignore", invalid="ignore"):
        fitted = fit_damped_modes(t, swing, seeds)
    main, others = fitted[0], [(m.frequency_hz, m.decay_per_s) for m in fitted[1:]]
    pole = (main.frequency_hz, main.decay_per_s)
    pressure = {"dp_slew_pa_per_m": (cols["p_slew_a"] - cols["p_slew_b"])[keep],
                "p_luff_piston_pa_per_m": cols["p_luff_piston"][keep]}
    gain = {}
    for name, signal in pressure.items():
        if name != in_plane_gain(mode):
            # The other plane's pressure has none of this plane's modes in it.
            gain[name] = amplitude_at_pole(t, signal, pole, []) / main.amplitude
            continue
        with np.errstate(over="ignore", invalid="ignore"):
            own = fit_damped_modes(t, signal, [main.frequency_hz, *(f for f, _ in others)])[0]
        # The pressure rings at the grab's poles; a fit that wandered off
        # the fitted one (onto a pressure-only feature) is not taken.
        if abs(own.frequency_hz / main.frequency_hz - 1.0) < 1e-3 and abs(own.decay_per_s - main.decay_per_s) \
                < 1e-3 * TWO_PI * main.frequency_hz:
            gain[name] = own.amplitude / main.amplitude
        else:
            gain[name] = amplitude_at_pole(t, signal, pole, others) / main.amplitude
    w = TWO_PI * main.frequency_hz
    return FreeSwingFit(main.frequency_hz, main.decay_per_s / math.hypot(main.decay_per_s, w),
                        gain["dp_slew_pa_per_m"], gain["p_luff_piston_pa_per_m"], main.amplitude)


# -- the survey ------------------------------------------------------------------------

@dataclass(frozen=True)
class SurveyResult:
    """What ``survey`` wrote, and the figures of modes.json."""

    out_dir: Path
    backends: tuple[str, ...]
    hydraulics: str
    maps: dict[str, SwingFrequencyMap] = field(repr=False)  # measured, per backend
    linear: SwingFrequencyMap = field(repr=False)
    summary: dict = field(repr=False)  # modes.json
    files: tuple[Path, ...]
    wall_s: float


def _deviation(linear: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """Per (points, MODES, QUANTITIES): relative for frequencies and gains,
    absolute for damping ratios."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = linear / measured - 1.0
    out = rel.copy()
    z = QUANTITIES.index("damping_ratio")
    out[..., z] = linear[..., z] - measured[..., z]
    return out


def _worst(dev: np.ndarray, lengths, luffs) -> dict:
    """Per mode and (in-plane) quantity: the largest |deviation| over the
    grid, signed, and where."""
    out = {}
    for k, name in enumerate(MODES):
        out[name] = {}
        for q in ("freq_hz", "damping_ratio", in_plane_gain(name)):
            d = dev[:, :, k, QUANTITIES.index(q)]
            i, j = np.unravel_index(int(np.nanargmax(np.abs(d))), d.shape)
            out[name][q] = {"max": float(d[i, j]), "cable_length_m": lengths[i], "luff_angle_rad": luffs[j]}
    return out


def _cross_plane(values: np.ndarray) -> float:
    """The largest cross-plane gain over the in-plane one."""
    worst = 0.0
    for k, name in enumerate(MODES):
        own = QUANTITIES.index(in_plane_gain(name))
        other = QUANTITIES.index("p_luff_piston_pa_per_m" if own == QUANTITIES.index("dp_slew_pa_per_m")
                                 else "dp_slew_pa_per_m")
        worst = max(worst, float(np.max(values[:, :, k, other] / values[:, :, k, own])))
    return worst


def survey(datasheet: Datasheet, out_dir: Path | str, *, cable: Axis | None = None, luff: Axis | None = None,
           backends: Sequence[str] = ("pybullet",), hydraulics: str = "none", tracking_bandwidth_hz: float = 1.0,
           model_options: ModelOptions | None = None, fmu_cache_dir: Path | None = None,
           progress: Callable[[str], None] | None = None) -> SurveyResult:
    """Measure the four swing modes at every grid point on each backend and
    write modes.csv, modes.parquet, modes.json, frequency.png and
    pressure_gain.png to ``out_dir`` (module docstring). ``cable`` (m) and
    ``luff`` (rad) default to the datasheet's ranges, DEFAULT_CABLE_POINTS
    log-spaced lengths by DEFAULT_LUFF_POINTS angles."""
    start = time.perf_counter()
    backends = tuple(backends)
    if hydraulics not in HYDRAULICS_CHOICES:
        raise ValueError(f"hydraulics: {hydraulics!r} is not one of {', '.join(HYDRAULICS_CHOICES)}")
    for b in backends:
        if b not in BACKEND_CHOICES[:2]:
            raise ValueError(f"backend: {b!r} is not one of {', '.join(BACKEND_CHOICES[:2])}")
    d_cable, d_luff = default_axes(datasheet)
    cable, luff = cable or d_cable, luff or d_luff
    check_grid(datasheet, cable, luff)
    lengths, luffs = cable.values(log=True), luff.values(log=False)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    kw = dict(hydraulics=hydraulics, tracking_bandwidth_hz=tracking_bandwidth_hz, model_options=model_options)
    linear = SwingFrequencyMap.for_datasheet(datasheet, lengths, luffs, **kw)
    maps, walls = {}, {}
    for b in backends:
        t0 = time.perf_counter()
        table = np.empty_like(linear.values)
        for i, length in enumerate(lengths):
            for j, angle in enumerate(luffs):
                for k, name in enumerate(MODES):
                    table[i, j, k] = free_swing(datasheet, length, angle, name, backend=b,
                                                fmu_cache_dir=fmu_cache_dir, **kw).as_tuple()
                if progress:
                    progress(f"{b}: {length:.4g} m, {math.degrees(angle):.4g} deg")
        walls[b] = time.perf_counter() - t0
        maps[b] = SwingFrequencyMap(lengths, luffs, table, MapOrigin("free swing", b, hydraulics, None, None))

    # The interpolation error of this grid: the linear model's map against
    # the linear model at the cell centres (the measured map is as smooth:
    # it differs from the linear one by a smooth few 1e-5 with ideal drives).
    def exact(length, angle):
        v = rebuilt_mode_values(datasheet, length, angle, **kw)
        return np.array([v[name].as_tuple() for name in MODES])

    errors = measure_interpolation_error(linear, exact) if len(lengths) > 1 or len(luffs) > 1 else None
    maps = {b: m.with_interpolation_error(errors) for b, m in maps.items()}
    summary = {
        "datasheet": str(datasheet.source), "hydraulics": hydraulics,
        "tracking_bandwidth_hz": tracking_bandwidth_hz, "timestep_s": TIMESTEP_S, "amplitude_rad": AMPLITUDE_RAD,
        "rows": "the free swing of each backend's twin, fitted (grabtwin.assist.mode_survey)",
        "configuration": "twin built at each grid length, its drives' gains set at each grid luff angle",
        "deviations": "linear / free swing - 1 for frequencies and pressure gains, difference for damping ratios",
        "grid": {"cable_length_m": list(lengths), "luff_angle_rad": list(luffs),
                 "luff_angle_deg": [math.degrees(a) for a in luffs]},
        "interpolation_error": errors,
        "backends": {b: {"linear_vs_free_swing": _worst(_deviation(linear.values, m.values), lengths, luffs),
                         "cross_plane_gain_max": _cross_plane(m.values), "wall_s": walls[b]}
                     for b, m in maps.items()},
    }
    if len(backends) == 2:
        a, b = (maps[x].values for x in backends)
        summary["engines"] = {"pair": list(backends),
                              "max_deviation": _worst(_deviation(a, b), lengths, luffs)}
    files = write_outputs(out, maps, summary)
    return SurveyResult(out, backends, hydraulics, maps, linear, summary, files, time.perf_counter() - start)


# -- the files -----------------------------------------------------------------------------

def write_outputs(out: Path, maps: dict[str, SwingFrequencyMap], summary: dict) -> tuple[Path, ...]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = [r for b, m in maps.items() for r in m.rows(b)]
    csv_path, parquet_path, json_path = out / TABLE_CSV, out / TABLE_PARQUET, out / TABLE_JSON
    with csv_path.open("w", encoding="utf-8", newline="") as f:
        f.write(",".join(TABLE_COLUMNS) + "\n")
        for r in rows:
            # repr: the shortest text that reads back to the same double.
            f.write(",".join(r[c] if isinstance(r[c], str) else repr(float(r[c])) for c in TABLE_COLUMNS) + "\n")
    table = pa.table({c: pa.array([r[c] for r in rows], type=pa.string() if c in ("backend", "mode")
                                  else pa.float64()) for c in TABLE_COLUMNS})
    pq.write_table(table, parquet_path)
    json_path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    pngs = heat_maps(out, maps, summary)
    return (csv_path, parquet_path, json_path, *pngs)


def heat_maps(out: Path, maps: dict[str, SwingFrequencyMap], summary: dict) -> tuple[Path, Path]:
    """frequency.png and pressure_gain.png: per mode (rows) and engine
    (columns, side by side), over cable length (log) x luff angle (deg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    engines = summary.get("engines")
    for stem, title, pick, unit, scale in (
            ("frequency", "swing frequency", lambda name: "freq_hz", "Hz", 1.0),
            ("pressure_gain", "pressure per metre of grab swing", in_plane_gain, "bar/m", 1e-5)):
        fig, axes = plt.subplots(len(MODES), len(maps), figsize=(4.2 * len(maps) + 0.6, 2.6 * len(MODES)),
                                 squeeze=False, constrained_layout=True)
        for c, (backend, fmap) in enumerate(maps.items()):
            lengths, luffs = np.array(fmap.cable_lengths_m), np.degrees(fmap.luffs_rad)
            for r, name in enumerate(MODES):
                q = pick(name)
                z = fmap.values[:, :, r, QUANTITIES.index(q)].T * scale
                ax = axes[r, c]
                mesh = ax.pcolormesh(lengths, luffs, z, shading="nearest" if min(z.shape) < 2 else "gouraud")
                if len(lengths) > 1:
                    ax.set_xscale("log")
                label = "Δp_slew" if q == "dp_slew_pa_per_m" else ("p_luff_piston" if q != "freq_hz" else "f")
                ax.set_title(f"{backend}: {name} ({label})", fontsize=9)
                ax.set_xlabel("cable length [m]", fontsize=8)
                ax.set_ylabel("luff [deg]", fontsize=8)
                fig.colorbar(mesh, ax=ax, label=unit)
        sup = f"{title} ({summary['hydraulics']} hydraulics)"
        if engines:
            worst = max(abs(v[q]["max"]) for v in engines["max_deviation"].values() for q in v
                        if q == ("freq_hz" if stem == "frequency" else q) and q != "damping_ratio")
            sup += f"; engines differ by at most {worst:.1e} (relative)"
        fig.suptitle(sup, fontsize=10)
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths[0], paths[1]


def summary_table(result: SurveyResult) -> str:
    """A short table for the terminal: per mode the range over the grid and
    the largest deviations."""
    lines = [f"{'mode':<13} {'freq [Hz]':>16} {'damping ratio':>18} {'gain [bar/m]':>16}  "
             + "  ".join(f"{b} lin-free f" for b in result.backends)
             + ("  engines f" if "engines" in result.summary else "")]
    first = result.maps[result.backends[0]].values
    for k, name in enumerate(MODES):
        f = first[:, :, k, 0]
        z = first[:, :, k, 1]
        g = first[:, :, k, QUANTITIES.index(in_plane_gain(name))] * 1e-5
        row = (f"{name:<13} {f.min():7.4f}..{f.max():<7.4f} {z.min():8.1e}..{z.max():<8.1e} "
               f"{g.min():7.3g}..{g.max():<7.3g} ")
        for b in result.backends:
            dev = result.summary["backends"][b]["linear_vs_free_swing"][name]["freq_hz"]["max"]
            row += f" {dev:>+{len(b) + 12}.1e}"
        if "engines" in result.summary:
            row += f"  {result.summary['engines']['max_deviation'][name]['freq_hz']['max']:>+9.1e}"
        lines.append(row)
    return "\n".join(lines)
