"""The validation suite's cases: the twin on both engines against closed forms.

Every case runs the bundled sample machine (grabtwin/data/sample,
"DWHG type C"), changed where a closed form needs an idealisation (a
point-like grab, a lossless drive) through ``with_values``, on the test rig
of :mod:`grabtwin.validation.rig`, and compares what the engines produce
with a closed-form reference whose source is named in
:mod:`grabtwin.validation.references`.

Tolerances. Each case states the error its method makes -- the engines'
time step, the rope's discretisation, the rig's hold, the excitation
amplitude, the fit -- as an error budget computed beside the measurement
(``Row.budget``), and a tolerance a stated margin above the largest error
measured. The numbers in the comments were measured with this code
(both engines agree to 4e-10 or better in every case).

Frequencies are measured by the least-squares fit of damped sinusoids of
:mod:`grabtwin.validation.fit`, seeded at the reference. On these
noise-free records the fit is exact to < 1e-6 relative: halving the record
(6 -> 3 periods) moves no frequency by more than 1e-7.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grabtwin.io.datasheet import Datasheet, load_datasheet, with_values
from grabtwin.model.luff_geometry import lever_arm_m
from grabtwin.model.parameters import (
    MechanicalModel,
    luff_inertia_about_pivot_kg_m2,
    mechanical_model,
    slew_inertia_about_axis_kg_m2,
    static_luff_torque_nm,
    tip_position_m,
)
from grabtwin.twin.controller import PidGains
from grabtwin.twin.machine import Twin, max_stable_timestep_s
from grabtwin.twin.pressures import (
    annulus_area_m2,
    piston_area_m2,
    slew_displacement_m3_per_rad,
)
from grabtwin.twin.swing_modes import IdealDrives, linear_swing_modes
from grabtwin.validation import references as ref
from grabtwin.validation.chain import carriage_modes_hz, chain_modes_hz, twin_chain
from grabtwin.validation.fit import FittedMode, fit_damped_modes
from grabtwin.validation.free_swing import hanging_grab
from grabtwin.validation.pendulum import swing_frequencies_hz
from grabtwin.validation.rig import (
    UNDAMPED,
    PdHold,
    Pose,
    RigRecord,
    centred_slew_fmu,
    luff_hold,
    run_rig,
    slew_hold,
)

SAMPLE_DATASHEET = Path(__file__).resolve().parents[1] / "data" / "sample" / "sample-01-slew90-L05.toml"

# The samples' boom angle.
LUFF_RAD = math.radians(64.0)
# Hold of the joints that must not move in the swing cases: 40 Hz on the
# carriage's and the boom's own inertia. Its stiffness at the boom tip is
# 1.7e4 (5 m rope) to 9e4 (50 m) times the pendulum's restoring stiffness,
# a swing frequency lower by k_pendulum / (2 k_hold) = 7.5e-6 .. 1.3e-6,
# kept in the budget. w dt = 0.5 at 2 ms, inside the explicit PD's limit.
HOLD_HZ = 40.0
# Excitation of the swing cases: the rope deflected by 0.01 rad (finite-
# amplitude frequency change theta^2 / 16 = 6e-6).
SWING_RAD = 0.01
SWING_PERIODS = 6.0
# The engines' step: the replay's 2 ms, or less where a light rope's stiff
# segment modes need it (0.9 of Twin's own limit, which already has a
# factor 2 margin on stability).
MAX_TIMESTEP_S = 2e-3
SAMPLE_PERIOD_S = 0.01


# --- results ------------------------------------------------------------------


@dataclass(frozen=True)
class Row:
    """One checked quantity of one case on every backend."""

    case: str
    label: str
    quantity: str
    unit: str
    reference: float
    measured: Mapping[str, float]
    tolerance: float
    absolute: bool = False  # tolerance on measured - reference, else on the relative error
    budget: Mapping[str, float] = field(default_factory=dict)  # predicted error terms, same kind as the error
    extra: Mapping[str, float] = field(default_factory=dict)  # further figures worth reporting
    problems: tuple[str, ...] = ()  # preconditions of the reference that the run broke

    def error(self, backend: str) -> float:
        value = self.measured[backend]
        if self.absolute:
            return value - self.reference
        return value / self.reference - 1.0

    @property
    def errors(self) -> dict[str, float]:
        return {b: self.error(b) for b in self.measured}

    @property
    def passed(self) -> bool:
        return not self.problems and all(
            math.isfinite(e) and abs(e) <= self.tolerance for e in self.errors.values()
        )


@dataclass(frozen=True)
class Case:
    name: str
    title: str
    reference: str  # what the reference is
    source: str
    tolerance: float
    tolerance_note: str  # why this tolerance: the error budget and the margin
    run: Callable[[CaseContext], list[Row]]


@dataclass(frozen=True)
class CaseContext:
    datasheet: Datasheet
    backends: tuple[str, ...]
    fmu_cache_dir: Path | None = None


# --- shared helpers ---------------------------------------------------------------


def sample_datasheet() -> Datasheet:
    return load_datasheet(SAMPLE_DATASHEET)


def point_like(ds: Datasheet) -> Datasheet:
    """The grab as a point mass on a light rope: rope density 1 % and grab
    inertia 1e-4 of the sample's. The simple pendulum they make differs from
    sqrt(g / l) by < 2e-5 (the heavy-rope closed form says by how much; it
    is in each budget). Lighter still, the rope's segment modes would need
    steps below 0.5 ms."""
    return with_values(ds, {
        "cable.linear_density_kg_m": 0.01 * ds.cable.linear_density_kg_m,
        "grab.inertia_scale": 1e-4 * ds.grab.inertia_scale,
    })


def light_rope(ds: Datasheet) -> Datasheet:
    return with_values(ds, {"cable.linear_density_kg_m": 0.01 * ds.cable.linear_density_kg_m})


def timestep_s(model: MechanicalModel) -> float:
    return min(MAX_TIMESTEP_S, 0.9 * max_stable_timestep_s(model))


def _sample_every(dt: float) -> int:
    return max(1, round(SAMPLE_PERIOD_S / dt))


def slew_axis_inertia_kg_m2(model: MechanicalModel, luff_rad: float) -> float:
    """Carriage and boom about the slew axis, the boom's axial moment
    included (grabtwin.model.parameters.slew_inertia_about_axis_kg_m2 leaves
    it out: 1.2e-3 of the total on the sample machine, harmless for the
    controller gains it scales, not for a 1e-4 reference)."""
    b = model.boom
    c, s = math.cos(luff_rad), math.sin(luff_rad)
    r_com = model.pivot_radius_m + b.com_m[0] * c
    return model.upper_carriage.inertia.izz + b.inertia.ixx * s * s + b.inertia.iyy * c * c + b.mass_kg * r_com**2


def hold_shift(model: MechanicalModel, plane: str, pendulum_length_m: float) -> float:
    """Relative swing-frequency change by the hold's finite stiffness: the
    tip yields like a spring in series with the pendulum's horizontal
    stiffness m g / l, so w^2 drops by k_pendulum / k_hold."""
    w = 2.0 * math.pi * HOLD_HZ
    weight = (model.rope_mass_kg + model.grab.mass_kg) * model.gravity_m_s2
    if plane == "tangential":
        arm = tip_position_m(model, LUFF_RAD)[0]
        k_hold = slew_inertia_about_axis_kg_m2(model, LUFF_RAD) * w * w / arm**2
    else:
        arm = model.boom_length_m * math.sin(LUFF_RAD)
        k_hold = luff_inertia_about_pivot_kg_m2(model) * w * w / arm**2
    return -0.5 * (weight / pendulum_length_m) / k_hold


def symplectic_shift(frequency_hz: float, dt: float) -> float:
    """Frequency error of semi-implicit Euler on an undamped mode:
    2 sin(w_d dt / 2) = w dt, i.e. +(w dt)^2 / 24."""
    x = 2.0 * math.pi * frequency_hz * dt
    return 2.0 * math.asin(0.5 * x) / x - 1.0


def _nearest(fits: Sequence[FittedMode], frequency_hz: float) -> FittedMode:
    return min(fits, key=lambda m: abs(m.frequency_hz - frequency_hz))


def _swing_signal(rec: RigRecord, plane: str) -> np.ndarray:
    # Slew held at 0: world y is across the boom, x along it.
    return rec.grab_com_m[:, 1] if plane == "tangential" else rec.grab_com_m[:, 0]


def _held_swing(ds: Datasheet, cable_length_m: float, plane: str, backend: str, guesses_hz: Sequence[float],
                *, hook_factor: float) -> tuple[list[FittedMode], float]:
    """Free swing with slew and luff held; the fitted modes and the step."""
    model = mechanical_model(ds, cable_length_m, UNDAMPED)
    dt = timestep_s(model)
    if plane == "tangential":
        pose = Pose(LUFF_RAD, swing_rad=(SWING_RAD, 0.0), hook_rad=(hook_factor * SWING_RAD, 0.0))
    else:
        pose = Pose(LUFF_RAD, swing_rad=(0.0, SWING_RAD), hook_rad=(0.0, hook_factor * SWING_RAD))
    rec = run_rig(ds, cable_length_m, pose, backend=backend, duration_s=SWING_PERIODS / min(guesses_hz),
                  timestep_s=dt, slew=slew_hold(HOLD_HZ), luff=luff_hold(HOLD_HZ),
                  sample_every=_sample_every(dt))
    return fit_damped_modes(rec.time_s, _swing_signal(rec, plane), list(guesses_hz)), dt


def _amplitude_budget(mode_index: int) -> dict[str, float]:
    """Mode 1 as a pendulum of the excitation's amplitude. Mode 2's shift
    with its own amplitude was measured, not derived (HOOK_FACTOR: up to
    -1.4e-5 at 5 m, less on longer ropes where mode 2 is excited less), so
    it is not in the computed budget."""
    return {"amplitude": ref.pendulum_amplitude_shift(SWING_RAD)} if mode_index == 0 else {}


def _damping_ratio(mode: FittedMode) -> float:
    return mode.decay_per_s / (2.0 * math.pi * mode.frequency_hz)


# --- 1. simple pendulum ---------------------------------------------------------


SIMPLE_LENGTHS_M = (5.0, 15.0, 40.0)
# Measured errors (both engines): -1.44e-5 (5 m), -2.7e-6 (15 m), +1.17e-5
# (40 m), the sum of the budget to 4e-7: idealisation -6e-7 .. +1.9e-5
# (light rope, small grab inertia), hold -7.5e-6 .. -1.4e-6, amplitude
# -6.3e-6, step < 1e-7, fit < 1e-6. Tolerance 1e-4: 7x the largest budget
# sum (1.44e-5).
SIMPLE_TOLERANCE = 1e-4
# An undamped model must not lose amplitude: semi-implicit Euler is
# symplectic, the measured |zeta| is < 7e-8 (fit). PyBullet's default link
# damping (0.04 /s), which the backend must switch off, gives zeta ~ 0.02.
# Tolerance 1e-4 absolute: 1000x the measured, 200x below that trap.
ZETA_TOLERANCE = 1e-4


def _simple_pendulum(ctx: CaseContext) -> list[Row]:
    ds = point_like(ctx.datasheet)
    g = ds.machine.gravity_m_s2
    rows = []
    for length in SIMPLE_LENGTHS_M:
        model = mechanical_model(ds, length, UNDAMPED)
        hg = hanging_grab(model, "tangential")
        ell = hg.rope_length_m + hg.com_below_attachment_m
        f_ref = ref.simple_pendulum_hz(ell, g)
        measured, zeta = {}, {}
        for backend in ctx.backends:
            fits, dt = _held_swing(ds, length, "tangential", backend, [f_ref], hook_factor=0.0)
            measured[backend] = fits[0].frequency_hz
            zeta[backend] = _damping_ratio(fits[0])
        budget = {
            "idealisation (light rope, small grab inertia)": swing_frequencies_hz(hg, 1)[0] / f_ref - 1.0,
            "hold compliance": hold_shift(model, "tangential", ell),
            "amplitude": ref.pendulum_amplitude_shift(SWING_RAD),
            "time step": symplectic_shift(f_ref, dt),
        }
        label = f"L = {length:g} m (l = {ell:.3f} m)"
        rows.append(Row("simple_pendulum", label, "swing frequency", "Hz", f_ref, measured, SIMPLE_TOLERANCE,
                        budget=budget, extra={"timestep_s": dt}))
        rows.append(Row("simple_pendulum", label, "damping ratio (none modelled)", "1", 0.0, zeta, ZETA_TOLERANCE,
                        absolute=True))
    return rows


# --- 2. compound pendulum on a string --------------------------------------------


COMPOUND_LENGTHS_M = (5.0, 10.0, 20.0)
# The grab is turned at the hook against the rope by 0.3 of the rope's
# deflection, which excites the grab-rocking mode 2 to 2e-3 .. 3e-4 of mode
# 1's amplitude (1.4 mm at 5 m); with the rope straight it gets 100x less.
# More is worse: mode 2's frequency falls with the square of its own
# amplitude, measured -3e-4 at 6.4 mm (5 m rope), so -1.4e-5 at 1.4 mm.
HOOK_FACTOR = -0.3
# Measured errors: mode 1 -8.6e-6 .. +1.9e-6, mode 2 -4.5e-5 .. -2.5e-5.
# Budget: idealisation (the 1 % rope's mass lowers mode 2 by up to 4.7e-5
# at 20 m; the reference's rope is massless), hold <= 7.5e-6, amplitude
# 6e-6 (mode 1) and ~1.4e-5 (mode 2, see HOOK_FACTOR), step <= 1.4e-6, fit
# < 1e-6. Tolerance 1.5e-4: 2.5x the largest budget sum (6e-5). Longer
# ropes are the heavy-rope case's: at 50 m the 1 % rope already moves
# mode 2 by 1.2e-4.
COMPOUND_TOLERANCE = 1.5e-4


def _compound_pendulum(ctx: CaseContext) -> list[Row]:
    ds = light_rope(ctx.datasheet)
    g = ds.machine.gravity_m_s2
    rows = []
    for length in COMPOUND_LENGTHS_M:
        model = mechanical_model(ds, length, UNDAMPED)
        hg = hanging_grab(model, "tangential")
        f_ref = ref.string_and_body_hz(hg.rope_length_m, hg.grab_mass_kg, hg.com_below_attachment_m,
                                       hg.grab_inertia_kg_m2, g)
        heavy = swing_frequencies_hz(hg, 2)
        measured: list[dict[str, float]] = [{}, {}]
        for backend in ctx.backends:
            fits, dt = _held_swing(ds, length, "tangential", backend, f_ref, hook_factor=HOOK_FACTOR)
            for k in range(2):
                measured[k][backend] = _nearest(fits, f_ref[k]).frequency_hz
        for k in range(2):
            budget = {
                "idealisation (rope mass 1 %)": heavy[k] / f_ref[k] - 1.0,
                "hold compliance (mode 1 estimate)": hold_shift(model, "tangential", hg.rope_length_m
                                                                 + hg.com_below_attachment_m),
                **_amplitude_budget(k),
                "time step": symplectic_shift(f_ref[k], dt),
            }
            rows.append(Row("compound_pendulum", f"L = {length:g} m", f"swing mode {k + 1}", "Hz", f_ref[k],
                            measured[k], COMPOUND_TOLERANCE, budget=budget, extra={"timestep_s": dt}))
    return rows


# --- 3. heavy rope and rigid grab -----------------------------------------------


ROPE_CASES = ((5.0, "tangential"), (20.0, "tangential"), (50.0, "tangential"), (20.0, "radial"))
# Measured errors: mode 1 -1.8e-5 .. -1.1e-5; mode 2 -8.8e-6 .. +1.28e-4.
# The rope's discretisation (the twin's chain against the continuum,
# computed per row) dominates mode 2: +3.4e-5 at 20 m, +1.3e-4 at 50 m (4
# segments of 12.5 m, the model's default). Tolerance 3e-4: 2x the largest
# budget sum (1.4e-4, at 50 m).
ROPE_TOLERANCE = 3e-4


def _rope_and_grab(ctx: CaseContext) -> list[Row]:
    ds = ctx.datasheet
    rows = []
    for length, plane in ROPE_CASES:
        model = mechanical_model(ds, length, UNDAMPED)
        hg = hanging_grab(model, plane)
        f_ref = swing_frequencies_hz(hg, 2)
        chain = chain_modes_hz(twin_chain(model, plane), ds.machine.gravity_m_s2)
        measured: list[dict[str, float]] = [{}, {}]
        zeta: dict[str, float] = {}
        for backend in ctx.backends:
            fits, dt = _held_swing(ds, length, plane, backend, f_ref, hook_factor=HOOK_FACTOR)
            for k in range(2):
                measured[k][backend] = _nearest(fits, f_ref[k]).frequency_hz
            zeta[backend] = _damping_ratio(_nearest(fits, f_ref[0]))
        label = f"L = {length:g} m, {plane}, {model.segments} segment{'s' * (model.segments > 1)}"
        for k in range(2):
            budget = {
                "rope discretisation": chain[k] / f_ref[k] - 1.0,
                "hold compliance (mode 1 estimate)": hold_shift(model, plane, hg.rope_length_m
                                                                 + hg.com_below_attachment_m),
                **_amplitude_budget(k),
                "time step": symplectic_shift(f_ref[k], dt),
            }
            rows.append(Row("rope_and_grab", label, f"swing mode {k + 1}", "Hz", f_ref[k], measured[k],
                            ROPE_TOLERANCE, budget=budget, extra={"timestep_s": dt}))
        if plane == "tangential" and length == ROPE_CASES[0][0]:
            rows.append(Row("rope_and_grab", label, "damping ratio of mode 1 (none modelled)", "1", 0.0, zeta,
                            ZETA_TOLERANCE, absolute=True))
    return rows


# --- 4. axial bounce ------------------------------------------------------------


BOUNCE_LENGTHS_M = (5.0, 20.0)
# The boom tip is held by the luff hold, whose vertical compliance sits in
# series with the ropes: at 40 Hz it lowers the 4.7 Hz bounce by 5e-3, at
# 100 Hz by 8.4e-4 (5 m rope) and 2.1e-4 (20 m). The reference includes it
# (boom on its hold as a second degree of freedom); the hold runs at 100 Hz
# so that this correction stays small, with w dt = 0.31 at 0.5 ms.
BOUNCE_HOLD_HZ = 100.0
BOUNCE_TIMESTEP_S = 0.5e-3
BOUNCE_PERIODS = 20.0
BOUNCE_OFFSET_M = 1e-3  # initial extra stretch (static stretch: 11 mm at 5 m)
# Measured errors against the continuum: -2.2e-4 (5 m), +4.6e-4 (20 m),
# which is the twin's lumping of the rope: the grab bounces with the lower
# half of the lowest segment (m_seg / 2) where the continuous rope adds
# about m_rope / 3 (budget "rope discretisation", computed per row);
# against the twin's own lumped mass the measured error is 1e-5, the time
# step's (w dt)^2 / 24 = 9e-6. Tolerance 1e-3: 2x the largest budget sum
# (4.7e-4); a 1 % error in the rope stiffness would be 5e-3.
BOUNCE_TOLERANCE = 1e-3


def _bounce_support(model: MechanicalModel) -> float:
    """The support factor of the boom tip on the 100 Hz hold."""
    arm = model.boom_length_m * math.cos(LUFF_RAD)  # vertical tip motion per radian of luff
    j = luff_inertia_about_pivot_kg_m2(model)
    w = 2.0 * math.pi * BOUNCE_HOLD_HZ
    above = model.rope_mass_kg - model.rope_half.mass_kg  # rope above the stretch joint rides with the tip
    return ref.series_support_factor(
        spring_n_m=model.axial_stiffness_n_m, mass_kg=model.grab.mass_kg + model.rope_half.mass_kg,
        support_mass_kg=j / arm**2 + above, support_stiffness_n_m=j * w * w / arm**2,
        support_damping_n_s=2.0 * j * w / arm**2,
    )


def _axial_bounce(ctx: CaseContext) -> list[Row]:
    ds = ctx.datasheet
    rows = []
    for length in BOUNCE_LENGTHS_M:
        model = mechanical_model(ds, length, UNDAMPED)
        k, m_grab, m_rope = model.axial_stiffness_n_m, model.grab.mass_kg, model.rope_mass_kg
        f_bar = ref.bar_with_end_mass_hz(k, m_rope, m_grab)
        support = _bounce_support(model)
        f_ref = f_bar * support
        f_lumped = math.sqrt(k / (m_grab + model.rope_half.mass_kg)) / (2.0 * math.pi)
        measured = {}
        for backend in ctx.backends:
            rec = run_rig(ds, length, Pose(LUFF_RAD, stretch_offset_m=BOUNCE_OFFSET_M), backend=backend,
                          duration_s=BOUNCE_PERIODS / f_ref, timestep_s=BOUNCE_TIMESTEP_S,
                          slew=slew_hold(BOUNCE_HOLD_HZ), luff=luff_hold(BOUNCE_HOLD_HZ), sample_every=4)
            measured[backend] = fit_damped_modes(rec.time_s, rec.grab_com_m[:, 2], [f_ref])[0].frequency_hz
        budget = {
            "rope discretisation (lumped m_seg / 2)": f_lumped / f_bar - 1.0,
            "time step": symplectic_shift(f_ref, BOUNCE_TIMESTEP_S),
        }
        extra = {"f_continuum_rigid_support_hz": f_bar, "support_factor": support,
                 "f_rayleigh_hz": math.sqrt(k / (m_grab + m_rope / 3.0)) / (2.0 * math.pi),
                 "f_twin_lumped_hz": f_lumped, "timestep_s": BOUNCE_TIMESTEP_S}
        rows.append(Row("axial_bounce", f"L = {length:g} m, hold {BOUNCE_HOLD_HZ:g} Hz", "bounce frequency", "Hz",
                        f_ref, measured, BOUNCE_TOLERANCE, budget=budget, extra=extra))
    return rows


# --- 5. slew hydraulic natural frequency ---------------------------------------


SLEW_LENGTHS_M = (5.0, 20.0)
SLEW_TIMESTEP_S = 1e-3  # the FMUs' nominal communication step
SLEW_INITIAL_RATE_RAD_S = 5e-3  # +-16 bar in each line, far from tank and relief
SLEW_PERIODS = 20.0
# The reference is Merritt's f_h with J_t = carriage + boom + R^2 times the
# apparent mass, at f_h, of the continuous heavy rope carrying the rigid
# grab (references.hanging_apparent_mass_kg: the closed form of the
# pendulum cases, driven at the sheave), solved for f_h. The twin's own
# discretised rope (its linear chain, grabtwin.validation.chain) is not in
# the reference: how far its apparent inertia moves f_h is the budget's
# "rope discretisation" term, computed per row: +1.4e-6 (5 m, 1 segment),
# +2.76e-5 (20 m, 2 segments). Measured errors against the chain were
# -5.0e-6 (5 m) and -8e-7 (20 m), so against the continuum -3.6e-6 and
# +2.7e-5. Budget: the rope discretisation, the staggered co-simulation's
# symplectic coupling +(w dt)^2 / 24 = +1.7e-6 at 1 ms, semi-implicit Euler
# on the carriage +1.6e-6, fit < 1e-6; largest sum 3.1e-5 (20 m).
# Tolerance 5e-5: 1.6x that; leaving out the hanging grab's apparent
# inertia would be 2.5e-2 (5 m), forward-Euler coupling -1.3e-5.
SLEW_TOLERANCE = 5e-5


def lossless_slew(ds: Datasheet) -> Datasheet:
    """No friction, damping or leakage, efficiency 1: the drive Merritt's
    undamped formula describes (the FMU's efficiency convention is tested
    in tests/test_fmus_physics.py)."""
    return with_values(ds, {
        "upper_carriage.slew_friction_nm": 0.0, "upper_carriage.slew_damping_nm_s": 0.0,
        "slew_drive.leakage_m3_s_pa": 0.0, "slew_drive.mech_efficiency": 1.0,
    })


def _slew_hydraulic(ctx: CaseContext) -> list[Row]:
    ds = lossless_slew(ctx.datasheet)
    sd = ds.slew_drive
    g = ds.machine.gravity_m_s2
    dm = slew_displacement_m3_per_rad(sd)
    k_h = ref.hydraulic_stiffness_nm_rad(displacement_m3_rad=dm, bulk_modulus_pa=sd.bulk_modulus_pa,
                                         line_volume_m3=sd.line_volume_m3, mech_efficiency=sd.mech_efficiency)
    p_mean = 0.5 * (sd.supply_pressure_pa + sd.tank_pressure_pa)
    rows = []
    for length in SLEW_LENGTHS_M:
        model = mechanical_model(ds, length, UNDAMPED)
        j0 = slew_axis_inertia_kg_m2(model, LUFF_RAD)
        radius = tip_position_m(model, LUFF_RAD)[0]
        f_decoupled = ref.merritt_hz(k_h, j0)
        # The twin's chain: the seeds of the fit and the discretisation budget.
        modes = carriage_modes_hz(twin_chain(model, "tangential"), g, inertia_kg_m2=j0, stiffness_nm_rad=k_h,
                                  radius_m=radius)
        f_chain = float(modes[np.argmin(np.abs(modes - f_decoupled))])
        hg = hanging_grab(model, "tangential")

        def apparent_mass(omega, hg=hg):
            return ref.hanging_apparent_mass_kg(hg.rope_length_m, hg.rope_mass_per_m, hg.grab_mass_kg,
                                                hg.com_below_attachment_m, hg.grab_inertia_kg_m2, g, omega)

        f_ref = ref.merritt_with_hanging_load_hz(k_h, j0, radius, apparent_mass, f_chain)
        # The hanging grab's apparent inertia at f_ref: Merritt's formula
        # solved for J_t at the coupled frequency.
        j_total = k_h / (2.0 * math.pi * f_ref) ** 2
        guesses = [float(f) for f in modes[:3]]
        measured, zeta, problems = {}, {}, []
        for backend in ctx.backends:
            rec = run_rig(ds, length, Pose(LUFF_RAD, slew_rate_rad_s=SLEW_INITIAL_RATE_RAD_S), backend=backend,
                          duration_s=SLEW_PERIODS / f_ref, timestep_s=SLEW_TIMESTEP_S,
                          slew=centred_slew_fmu(p_mean, p_mean, cache_dir=ctx.fmu_cache_dir),
                          luff=luff_hold(HOLD_HZ), sample_every=_sample_every(SLEW_TIMESTEP_S))
            p_a, p_b = rec.pressures["p_slew_a"], rec.pressures["p_slew_b"]
            lo, hi = min(p_a.min(), p_b.min()), max(p_a.max(), p_b.max())
            if lo <= sd.tank_pressure_pa or hi >= sd.relief_pressure_pa:
                problems.append(f"{backend}: line pressure reached tank or relief ({lo:.4g}..{hi:.4g} Pa): "
                                "the make-up or relief valves acted, the drive is not linear")
            h = _nearest(fit_damped_modes(rec.time_s, p_a - p_b, guesses), f_ref)
            measured[backend] = h.frequency_hz
            zeta[backend] = _damping_ratio(h)
        shift = ref.staggered_coupling_shift(2.0 * math.pi * f_ref, SLEW_TIMESTEP_S)
        budget = {"rope discretisation (the twin's chain against the continuum)": f_chain / f_ref - 1.0,
                  "staggered co-simulation coupling": shift,
                  "time step (mechanics)": symplectic_shift(f_ref, SLEW_TIMESTEP_S)}
        extra = {"f_grab_decoupled_hz": f_decoupled, "f_twin_chain_hz": f_chain, "J_carriage_boom_kg_m2": j0,
                 "J_total_kg_m2": j_total,
                 "k_h_nm_rad": k_h,
                 **{f"zeta_{b}": z for b, z in zeta.items()}, "timestep_s": SLEW_TIMESTEP_S}
        rows.append(Row("slew_hydraulic", f"L = {length:g} m, valve centred", "hydraulic natural frequency", "Hz",
                        f_ref, measured, SLEW_TOLERANCE, budget=budget, extra=extra, problems=tuple(problems)))
    return rows


# --- 6. static mast-cylinder pressure --------------------------------------------


STATIC_LUFF_DEG = (50.0, 64.0, 78.0)
STATIC_CABLE_M = 5.0
# The luff valve loop at the FMUs' 1 ms step.
STATIC_TIMESTEP_S = 1e-3
STATIC_DURATION_S = 20.0
STATIC_START_FACTOR = 0.95  # the piston starts 5 % below the holding pressure: the loop must find it
STATIC_ROD_START_PA = 2.0e6  # as logged on the samples at rest
STATIC_AVERAGE_PERIODS = 2  # of the radial swing, at the end of the run
# The boom dips when the piston starts low; the dip sets the grab swinging,
# which modulates the pressure at the swing frequency. Averaged over whole
# periods of the radial swing that modulation cancels but for a residual
# proportional to the swing (measured with the earlier valve loop, which
# closed the position loop through the valve: -6e-6 at 2 % start offset,
# -3.1e-5 at 10 %, falling to -7e-6 over 6 periods). Measured errors at 5 %
# with the cascade (tracking PID -> effort loop): -5.0e-6 (50 deg),
# -2.26e-5 (64 deg), -1.41e-5 (78 deg); an earlier tuning of the loop gave
# up to -3.7e-5. Tolerance 1e-4 (0.017 bar of 170, a sixth of the log's
# 0.1 bar resolution): 4.4x the largest measured now, 2.7x the earlier.
STATIC_TOLERANCE = 1e-4


def _full_hydraulics(ctx: CaseContext, luff_rad: float, p_piston0: float):
    """Slew and luff drives as in a replay with --hydraulics full (tracking
    at the replay's 1 Hz, or what the valves can carry), the piston starting
    at ``p_piston0``."""
    from grabtwin.twin.controller import Pid
    from grabtwin.twin.drives import FmuMappings, LuffFmuDrive, SlewFmuDrive, tracking_gains_for

    ds = ctx.datasheet
    sd = ds.slew_drive
    bandwidth_hz = 1.0  # the replay's tracking bandwidth

    def slew_fmu(twin):
        p = 0.5 * (sd.supply_pressure_pa + sd.tank_pressure_pa)
        gains = tracking_gains_for(ds, twin.model, luff_rad, bandwidth_hz, "full")[0]
        return SlewFmuDrive(ds, FmuMappings().slew_mapping(), pid=Pid(gains, twin.timestep_s), dt=twin.timestep_s,
                            t0=0.0, p_a0=p, p_b0=p, cache_dir=ctx.fmu_cache_dir)

    def luff_fmu(twin):
        gains = tracking_gains_for(ds, twin.model, luff_rad, bandwidth_hz, "full")[1]
        return LuffFmuDrive(ds, FmuMappings().luff_mapping(), pid=Pid(gains, twin.timestep_s), dt=twin.timestep_s,
                            t0=0.0, p_piston0=p_piston0, p_rod0=STATIC_ROD_START_PA, cache_dir=ctx.fmu_cache_dir)

    return slew_fmu, luff_fmu


def _static_pressure(ctx: CaseContext) -> list[Row]:
    ds = ctx.datasheet
    ld = ds.luff_drive
    a_p, a_r = piston_area_m2(ld), annulus_area_m2(ld)
    rows = []
    for deg in STATIC_LUFF_DEG:
        luff = math.radians(deg)
        model = mechanical_model(ds, STATIC_CABLE_M, UNDAMPED)
        force0 = static_luff_torque_nm(model, luff) / float(lever_arm_m(ds, luff))
        p_hold0 = ref.piston_pressure_pa(force_n=force0, cylinders=ld.cylinders, piston_area_m2=a_p,
                                         annulus_area_m2=a_r, rod_pressure_pa=STATIC_ROD_START_PA)

        slew_fmu, luff_fmu = _full_hydraulics(ctx, luff, STATIC_START_FACTOR * p_hold0)
        period = 1.0 / swing_frequencies_hz(hanging_grab(model, "radial"), 1)[0]
        measured, reference, problems = {}, {}, []
        for backend in ctx.backends:
            rec = run_rig(ds, STATIC_CABLE_M, Pose(luff), backend=backend, duration_s=STATIC_DURATION_S,
                          timestep_s=STATIC_TIMESTEP_S, slew=slew_fmu, luff=luff_fmu, sample_every=5)
            window = rec.time_s >= rec.time_s[-1] - STATIC_AVERAGE_PERIODS * period
            p_piston, p_rod = rec.pressures["p_luff_piston"], rec.pressures["p_luff_rod"]
            lever = lever_arm_m(ds, rec.luff_rad[window])
            torque = np.array([static_luff_torque_nm(model, float(q)) for q in rec.luff_rad[window]])
            p_ref = ref.piston_pressure_pa(force_n=torque / lever, cylinders=ld.cylinders, piston_area_m2=a_p,
                                           annulus_area_m2=a_r, rod_pressure_pa=p_rod[window])
            measured[backend] = float(np.mean(p_piston[window]))
            reference[backend] = float(np.mean(p_ref))
            late = p_piston[window]
            if late.min() <= ld.tank_pressure_pa * 1.01 or late.max() >= 0.99 * ld.relief_pressure_pa:
                problems.append(f"{backend}: the piston pressure still reaches the relief or make-up valves "
                                f"({late.min():.4g}..{late.max():.4g} Pa): the valve loop did not settle")
        # The rod side keeps what the closed chamber holds; the reference
        # uses its simulated value, identical on both engines to 1e-12.
        p_ref_value = float(np.mean(list(reference.values())))
        extra = {"p_rod_pa": float(np.mean(p_rod[window])), "p_piston_start_pa": STATIC_START_FACTOR * p_hold0,
                 "cylinder_force_n": force0, "timestep_s": STATIC_TIMESTEP_S,
                 **{f"reference_{b}_pa": v for b, v in reference.items()}}
        rows.append(Row("static_luff_pressure", f"luff {deg:g} deg, L = {STATIC_CABLE_M:g} m", "p_luff_piston", "Pa",
                        p_ref_value, measured, STATIC_TOLERANCE, extra=extra, problems=tuple(problems)))
    return rows


# --- 7. swing under a slewing boom ------------------------------------------------


SLEWING_LENGTHS_M = (5.0, 15.0)
SLEWING_RATE_RAD_S = 0.1  # a 90 deg slew in 16 s, as on the samples
SLEWING_PERIODS = 12.0  # two beats of the pair of modes 2 Omega apart
# Measured errors: f_slow -2.7e-5 .. -4.7e-6, f_fast -3.5e-5 .. -2.1e-5,
# offset +2.6e-5 .. -1.9e-5. Budget as the simple pendulum's (hold,
# amplitude incl. the radial swing about the conical equilibrium,
# idealisation): -2e-5 .. -4e-6; the rest (<= 1.5e-5) is the frequency's
# dependence on the amplitude of the other mode, which the budget does not
# model. Tolerance 1e-4: 3x the largest measured. The effect measured is a
# +-9 % split (5 m) of the swing frequency.
SLEWING_TOLERANCE = 1e-4


def _rotating_frame(rec: RigRecord, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Grab position relative to the boom tip, in the turning carriage's
    axes: (radial, tangential)."""
    psi = rec.slew_rad
    x, y = rec.grab_com_m[:, 0], rec.grab_com_m[:, 1]
    radial = x * np.cos(psi) + y * np.sin(psi) - radius_m
    tangential = -x * np.sin(psi) + y * np.cos(psi)
    return radial, tangential


def _offset(t: np.ndarray, x: np.ndarray, modes: Sequence[FittedMode]) -> float:
    """The constant of x(t) = c + sum of the fitted damped sinusoids (linear
    least squares at the fitted frequencies and decays)."""
    t = t - t[0]
    cols = [np.ones_like(t)]
    for m in modes:
        e = np.exp(-m.decay_per_s * t)
        cols += [e * np.cos(2 * math.pi * m.frequency_hz * t), e * np.sin(2 * math.pi * m.frequency_hz * t)]
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), x, rcond=None)
    return float(coef[0])


def _slewing_swing(ctx: CaseContext) -> list[Row]:
    ds = point_like(ctx.datasheet)
    g = ds.machine.gravity_m_s2
    rows = []
    for length in SLEWING_LENGTHS_M:
        model = mechanical_model(ds, length, UNDAMPED)
        hg = hanging_grab(model, "tangential")
        ell = hg.rope_length_m + hg.com_below_attachment_m
        radius = tip_position_m(model, LUFF_RAD)[0]
        alpha, f_slow, f_fast = ref.rotating_pendulum(ell, radius, SLEWING_RATE_RAD_S, g)
        f0 = ref.simple_pendulum_hz(ell, g)
        dt = timestep_s(model)
        slow, fast, offset = {}, {}, {}
        for backend in ctx.backends:
            rec = run_rig(ds, length, Pose(LUFF_RAD, slew_rate_rad_s=SLEWING_RATE_RAD_S, swing_rad=(SWING_RAD, 0.0)),
                          backend=backend, duration_s=SLEWING_PERIODS / f0, timestep_s=dt,
                          slew=slew_hold(HOLD_HZ), luff=luff_hold(HOLD_HZ), sample_every=_sample_every(dt))
            radial, tangential = _rotating_frame(rec, radius)
            fits = fit_damped_modes(rec.time_s, tangential, [f_slow, f_fast])
            slow[backend] = _nearest(fits, f_slow).frequency_hz
            fast[backend] = _nearest(fits, f_fast).frequency_hz
            offset[backend] = _offset(rec.time_s, radial, fit_damped_modes(rec.time_s, radial, [f_slow, f_fast]))
        budget = {
            "idealisation (light rope, small grab inertia)": swing_frequencies_hz(hg, 1)[0] / f0 - 1.0,
            "hold compliance": hold_shift(model, "tangential", ell),
            # Started plumb, the grab also swings radially about the conical
            # equilibrium, by alpha.
            "amplitude": ref.pendulum_amplitude_shift(math.hypot(SWING_RAD, alpha)),
        }
        label = f"L = {length:g} m, Omega = {SLEWING_RATE_RAD_S:g} rad/s"
        extra = {"f_static_hz": f0, "alpha_rad": alpha, "timestep_s": dt}
        rows.append(Row("slewing_swing", label, "slow mode (rotating frame)", "Hz", f_slow, slow, SLEWING_TOLERANCE,
                        budget=budget, extra=extra))
        rows.append(Row("slewing_swing", label, "fast mode (rotating frame)", "Hz", f_fast, fast, SLEWING_TOLERANCE,
                        budget=budget, extra=extra))
        rows.append(Row("slewing_swing", label, "conical deflection l sin(alpha)", "m", ell * math.sin(alpha), offset,
                        SLEWING_TOLERANCE, extra=extra))
    return rows



# --- 8. the boom bending sideways --------------------------------------------------


BOOM_LENGTHS_M = (5.0, 20.0)
# Sideways tip stiffness of the case's boom: what the samples' split between
# the radial and the tangential swing implies (m g / k ~ 0.35 m, spec copy of
# the datasheet format, "Keys grabtwin adds").
BOOM_LATERAL_STIFFNESS_N_M = 3.2e5
# Measured errors, both engines alike: swing -1.75e-5 (5 m), -2.3e-6 (20 m),
# the budget's sum to 3.2e-6 (idealisation -7e-7 .. +9e-6, hold -7.4e-6 ..
# -2.6e-6, amplitude -6.3e-6). Tolerance 1e-4, as the simple pendulum's:
# 5.7x the largest. The boom's own mode: -3.4e-4 (5 m), -4.6e-4 (20 m)
# against budgets of -2.3e-4 and -2.7e-4 (the hold's yield -1.9e-4 .. -2e-4,
# the light rope -4e-5 .. -8e-5): the engines put it 1.1e-4 .. 2e-4 below the
# twin's linear model, independent of the hold (20, 40, 80 Hz) and of the
# step (0.5 ms, 1 ms), not explained. It is checked for existing where the
# model puts it, to 1e-3 (2.2x the largest); the swing is what the twin is for.
BOOM_TOLERANCE = 1e-4
BOOM_MODE_TOLERANCE = 1e-3


def lateral_boom(ds: Datasheet) -> Datasheet:
    return with_values(ds, {"boom.lateral_stiffness_n_m": BOOM_LATERAL_STIFFNESS_N_M})


def _hold_gains(model: MechanicalModel) -> IdealDrives:
    """The rig's PD holds (grabtwin.validation.rig.PdHold at HOLD_HZ) as the
    linear model's drives."""
    w = 2.0 * math.pi * HOLD_HZ

    def pd(inertia: float) -> PidGains:
        return PidGains(kp=inertia * w * w, ki=0.0, kd=2.0 * inertia * w)

    return IdealDrives(pd(slew_inertia_about_axis_kg_m2(model, LUFF_RAD)), pd(luff_inertia_about_pivot_kg_m2(model)))


def _boom_lateral(ctx: CaseContext) -> list[Row]:
    ds = lateral_boom(point_like(ctx.datasheet))
    g = ds.machine.gravity_m_s2
    rows = []
    for length in BOOM_LENGTHS_M:
        model = mechanical_model(ds, length, UNDAMPED)
        hg = hanging_grab(model, "tangential")
        ell = hg.rope_length_m + hg.com_below_attachment_m
        b = model.boom
        carried = model.rope_mass_kg + model.grab.mass_kg
        # The hinge's stiffness: the spring less gravity on the tilted boom
        # and on what its tip carries (both sink as it turns about z_b).
        hinge = model.boom_lateral_stiffness_nm_rad - g * math.sin(LUFF_RAD) * (
            b.mass_kg * b.com_m[0] + carried * model.boom_length_m)
        f_ref = ref.pendulum_on_hinged_boom_hz(model.boom_lateral_inertia_kg_m2, hinge, model.boom_length_m,
                                               hg.grab_mass_kg, ell, g)
        # The twin's own linear model with the carriage locked: what the
        # light rope and the small grab inertia move against the point mass.
        locked = linear_swing_modes(model, LUFF_RAD, drives=None)
        twin_linear = (locked.first("tangential").freq_hz, locked.of("tangential", "boom")[0].freq_hz)
        # The rig's 40 Hz hold on the slew, in the same linear model: the
        # boom's own mode leans on the carriage, which the hold lets yield.
        held = linear_swing_modes(model, LUFF_RAD, drives=_hold_gains(model))
        twin_held = (held.first("tangential").freq_hz, held.of("tangential", "boom")[0].freq_hz)
        measured: list[dict[str, float]] = [{}, {}]
        dt = timestep_s(model)
        for backend in ctx.backends:
            fits, dt = _held_swing(ds, length, "tangential", backend, f_ref, hook_factor=0.0)
            for k in range(2):
                measured[k][backend] = _nearest(fits, f_ref[k]).frequency_hz
        label = f"L = {length:g} m, k = {BOOM_LATERAL_STIFFNESS_N_M:g} N/m"
        for k, name in enumerate(("swing", "boom's own mode")):
            terms = {
                "idealisation (light rope, small grab inertia; the twin's linear model)": twin_linear[k] / f_ref[k] - 1,
                "hold compliance (the twin's linear model with the hold)": twin_held[k] / twin_linear[k] - 1,
                **_amplitude_budget(k),
                "time step": symplectic_shift(f_ref[k], dt),
            }
            if k == 0:
                rows.append(Row("boom_lateral", label, name, "Hz", f_ref[k], measured[k], BOOM_TOLERANCE,
                                budget=terms, extra={"f_rigid_boom_hz": ref.simple_pendulum_hz(ell, g),
                                                     "timestep_s": dt}))
            else:
                # Not a budget: these terms leave 1.1e-4 .. 2e-4 unexplained
                # (BOOM_TOLERANCE's note), so they are reported, not summed.
                rows.append(Row("boom_lateral", label, name, "Hz", f_ref[k], measured[k], BOOM_MODE_TOLERANCE,
                                extra={**terms, "timestep_s": dt}))
    return rows

# --- 9. a slew ring that sticks ------------------------------------------------------


RING_CABLE_M = 5.0
RING_BREAKAWAY_NM = 1e6
RING_STIFFNESS_NM_RAD = 1e10  # F_c / sigma = 1e-4 rad of pre-sliding
RING_CARRIAGE_KG_M2 = 1e8  # the datasheet's largest: the ring's mode at 1.6 Hz, above the grab's swing
RING_GRAB_KG = 1000.0  # the lightest grab: its (m_grab + m_rope) R^2 is 8e-4 of the carriage's
RING_AMPLITUDE = 1e-4  # of F_c / sigma: the swing that keeps the ring at its tangent spring
RING_PERIODS = 12.0
RING_TORQUE = 0.5  # of F_c, the static load
# The load's cosine ramp, in ring periods: slow enough that the carriage
# follows the loading curve (the ring's deflection at the ramp's end lags
# the static one by +2.5e-4 at 32 periods, +1.1e-4 at 64, +2.8e-5 at 128).
RING_RAMP_PERIODS = 64.0
# Measured errors (both engines alike): frequency +1.6e-6 (the hanging load's
# and the amplitude's shifts are below 1e-5); deflection +1.1e-4, the ramp's
# lag above. Tolerances: 6x and 4.5x.
RING_FREQUENCY_TOLERANCE = 1e-5
RING_DEFLECTION_TOLERANCE = 5e-4


def sticking_ring(ds: Datasheet, *, sticking: bool = True) -> Datasheet:
    """The sample machine on a slew ring that sticks, the carriage at the
    datasheet's largest inertia and the lightest grab (ropes and their axial
    stiffness scaled with it): the carriage and boom move as one inertia on
    the ring, the hanging load a 8e-4 correction, lossless but for the ring.
    ``sticking`` False: the same ring with the datasheet's own law (no
    pre-sliding stiffness given: it slides at any rate)."""
    s = RING_GRAB_KG / ds.grab.mass_kg
    values = {
        "grab.mass_kg": RING_GRAB_KG,
        "cable.linear_density_kg_m": s * ds.cable.linear_density_kg_m,
        "cable.axial_stiffness_n": s * ds.cable.axial_stiffness_n,
        "upper_carriage.slew_inertia_kg_m2": RING_CARRIAGE_KG_M2,
        "upper_carriage.slew_friction_nm": RING_BREAKAWAY_NM,
        "upper_carriage.slew_damping_nm_s": 0.0,
    }
    if sticking:
        values["upper_carriage.slew_friction_stiffness_nm_rad"] = RING_STIFFNESS_NM_RAD
    return with_values(ds, values)


def _ring_run(ds: Datasheet, backend: str, duration_s: float, *, slew_rate: float = 0.0,
              torque: Callable[[float], float] = lambda t: 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The carriage on the ring with no drive but ``torque(t)``, the boom
    held at HOLD_HZ: (t, slew angle) at every step."""
    dt = timestep_s(mechanical_model(ds, RING_CABLE_M, UNDAMPED))
    with Twin(ds, RING_CABLE_M, backend=backend, timestep_s=dt, options=UNDAMPED) as twin:
        m = twin.model
        hold = PdHold(luff_inertia_about_pivot_kg_m2(m), HOLD_HZ, feedforward=static_luff_torque_nm(m, LUFF_RAD))
        twin.place(0.0, LUFF_RAD, slew_rate=slew_rate)
        n = round(duration_s / twin.timestep_s)
        t = twin.timestep_s * np.arange(n)
        angle = np.empty(n)
        for k in range(n):
            state = twin.read()
            angle[k] = state.q[twin.i_slew]
            twin.step(state, torque(float(t[k])),
                      hold(float(t[k]), state.q[twin.i_luff], state.qd[twin.i_luff], LUFF_RAD, 0.0))
        twin.backend.check()
        return t, angle


def _slew_ring(ctx: CaseContext) -> list[Row]:
    ds = sticking_ring(point_like(ctx.datasheet))
    model = mechanical_model(ds, RING_CABLE_M, UNDAMPED)
    # Above the grab's swing the hanging load stays behind: the ring moves
    # the carriage and boom alone.
    inertia = slew_inertia_about_axis_kg_m2(model, LUFF_RAD)
    f_ref = ref.dahl_presliding_hz(RING_STIFFNESS_NM_RAD, inertia)
    presliding = RING_BREAKAWAY_NM / RING_STIFFNESS_NM_RAD
    rate0 = RING_AMPLITUDE * presliding * 2.0 * math.pi * f_ref
    load = RING_TORQUE * RING_BREAKAWAY_NM
    deflection_ref = ref.dahl_deflection_rad(load, RING_BREAKAWAY_NM, RING_STIFFNESS_NM_RAD)
    ramp = RING_RAMP_PERIODS / f_ref

    def rising(t: float) -> float:
        return load * (0.5 - 0.5 * math.cos(math.pi * min(t, ramp) / ramp))

    frequency, deflection = {}, {}
    for backend in ctx.backends:
        t, angle = _ring_run(ds, backend, RING_PERIODS / f_ref, slew_rate=rate0)
        frequency[backend] = _nearest(fit_damped_modes(t, angle, [f_ref]), f_ref).frequency_hz
        t, angle = _ring_run(ds, backend, ramp, torque=rising)
        deflection[backend] = float(angle[-1])  # at the ramp's end, the load reached
    label = f"F_c = {RING_BREAKAWAY_NM:g} N.m, sigma = {RING_STIFFNESS_NM_RAD:g} N.m/rad"
    return [
        Row("slew_ring", label, "pre-sliding frequency", "Hz", f_ref, frequency, RING_FREQUENCY_TOLERANCE,
            extra={"amplitude_rad": RING_AMPLITUDE * presliding, "inertia_kg_m2": inertia}),
        Row("slew_ring", label, f"deflection under {RING_TORQUE:g} F_c", "rad", deflection_ref, deflection,
            RING_DEFLECTION_TOLERANCE, extra={"presliding_rad": presliding, "ramp_s": ramp}),
    ]


# --- the registry -------------------------------------------------------------------


CASES: tuple[Case, ...] = (
    Case("simple_pendulum", "Simple pendulum (point-like grab)",
         "f = sqrt(g / l) / 2 pi, l = rope as hung + grab CoM below the hook",
         "Thornton & Marion, Classical Dynamics of Particles and Systems, sec. 4.4",
         SIMPLE_TOLERANCE,
         "budget: idealisation <= 1.9e-5, hold <= 7.5e-6, amplitude 6.3e-6, step < 1e-7, fit < 1e-6, "
         "summing to the measured errors (<= 1.44e-5) within 4e-7; tolerance 7x. Damping: measured "
         "|zeta| < 7e-8, tolerance 1e-4 absolute (PyBullet's default link damping gives 0.02).",
         _simple_pendulum),
    Case("compound_pendulum", "Rigid grab on a light rope (compound double pendulum)",
         "both modes of the linearised string + rigid body: L I w^4 - g (I + M c^2 + M L c) w^2 + M g^2 c = 0",
         "Lagrange's equations of the double pendulum (e.g. Meirovitch, Fundamentals of Vibrations)",
         COMPOUND_TOLERANCE,
         "budget: idealisation (the 1 % rope against the massless one) <= 4.7e-5, hold <= 7.5e-6, "
         "amplitude 6.3e-6 (mode 1) and <= 1.4e-5 (mode 2, measured), step <= 1.4e-6; measured <= 4.5e-5; "
         "tolerance 2.5x the largest budget sum.",
         _compound_pendulum),
    Case("rope_and_grab", "Heavy rope and rigid grab (the sample machine)",
         "both swing modes of a continuous heavy rope carrying a rigid body (Bessel J0/Y0 boundary problem, "
         "grabtwin.validation.pendulum)",
         "D. Bernoulli's heavy chain; Meirovitch, Fundamentals of Vibrations, sec. 8.6",
         ROPE_TOLERANCE,
         "budget: rope discretisation (chain vs continuum, computed) <= 1.3e-4 at 50 m, hold <= 1.1e-5, "
         "amplitude 6.3e-6 (mode 1) and <= 1.4e-5 (mode 2, measured), step <= 2.2e-6; measured <= 1.28e-4; "
         "tolerance 2x the largest budget sum.",
         _rope_and_grab),
    Case("axial_bounce", "Axial bounce of the grab on the elastic ropes",
         "beta tan beta = m_rope / M, f = beta sqrt(k / m_rope) / 2 pi (bar with an end mass), times the "
         "support factor of the boom tip on its 100 Hz hold (2-DOF, -8.4e-4 at 5 m)",
         "Timoshenko, Young & Weaver, Vibration Problems in Engineering; Den Hartog, Mechanical Vibrations, ch. 3",
         BOUNCE_TOLERANCE,
         "budget: the twin lumps m_seg / 2 of rope with the grab (continuum ~ m_rope / 3): -2.3e-4 (5 m), "
         "+4.6e-4 (20 m); step 9e-6; measured = the lumping to 1e-5; tolerance 2x the largest budget sum.",
         _axial_bounce),
    Case("slew_hydraulic", "Slew drive's hydraulic natural frequency (valve centred)",
         "f_h = sqrt(2 beta D_m^2 / (V J_t)) / 2 pi, J_t = carriage + boom + R^2 times the apparent mass at f_h "
         "of the continuous heavy rope carrying the rigid grab, driven at the sheave (negative above the swing "
         "modes: the grab decouples)",
         "Merritt, Hydraulic Control Systems (1967), ch. 6; pendulum absorber: Den Hartog, Mechanical "
         "Vibrations, ch. 3; the heavy rope: Meirovitch, Fundamentals of Vibrations, sec. 8.6",
         SLEW_TOLERANCE,
         "budget: rope discretisation (the twin's chain against the continuum, computed) <= 2.8e-5 at 20 m, "
         "staggered (symplectic) co-simulation +(w dt)^2 / 24 = 1.7e-6 at 1 ms, mechanics step 1.6e-6, "
         "fit < 1e-6; measured <= 2.7e-5; tolerance 1.6x the largest budget sum (3.1e-5).",
         _slew_hydraulic),
    Case("static_luff_pressure", "Static mast-cylinder pressure (full hydraulics, boom and grab at rest)",
         "p_piston = (F / n + p_rod A_rod) / A_piston, F = static luff torque / lever arm",
         "statics of the boom (moment balance about the pivot) and of the piston",
         STATIC_TOLERANCE,
         "error: the residual of the swing's pressure modulation averaged over two radial swing periods "
         "(proportional to the 5 % start offset); measured <= 2.3e-5; tolerance 4.4x.",
         _static_pressure),
    Case("slewing_swing", "Swing under a boom slewing at constant rate (point-like grab)",
         "small oscillations of a spherical pendulum hung at radius R from an axis turning at Omega, about "
         "the conical-pendulum equilibrium tan(alpha) = Omega^2 (R + l sin alpha) / g (rotating frame)",
         "linearised Lagrange equations in the rotating frame (grabtwin.validation.references.rotating_pendulum); "
         "R = 0 limit: Foucault, Thornton & Marion ch. 10. No closed form for a rigid grab on a heavy rope: "
         "not checked",
         SLEWING_TOLERANCE,
         "budget as the simple pendulum's (-2e-5 .. -4e-6, plus <= 1.5e-5 of mode-amplitude coupling not "
         "modelled); measured <= 3.5e-5; tolerance 3x.",
         _slewing_swing),
    Case("slew_ring", "A slew ring that sticks (Dahl friction), the carriage on it alone",
         "pre-sliding: f = sqrt(sigma / J) / 2 pi; loaded from rest to T: theta = -(F_c / sigma) ln(1 - T / F_c)",
         "Dahl, A solid friction model (1968); Olsson et al., Friction models and friction compensation (1998)",
         RING_DEFLECTION_TOLERANCE,
         "frequency: measured +1.6e-6 on both engines, tolerance 1e-5 (6x); deflection: measured +1.1e-4, "
         "the 64-period load ramp's dynamic lag (+2.5e-4 at 32 periods, +2.8e-5 at 128), tolerance 5e-4 (4.5x).",
         _slew_ring),
    Case("boom_lateral", "Swing on a boom that bends sideways (point-like grab)",
         "the point mass on its string hung from a boom turning sideways on a hinge with a torsion spring: "
         "J l w^4 - (K l + g (J + m a^2)) w^2 + K g = 0, K the spring k L_boom^2 less gravity on the tilted boom",
         "linearised Lagrange equations of the two-degree-of-freedom system "
         "(grabtwin.validation.references.pendulum_on_hinged_boom_hz); Den Hartog, Mechanical Vibrations, ch. 3",
         BOOM_TOLERANCE,
         "swing: budget idealisation -7e-7 .. +9e-6 (the twin's own linear model, light rope), hold (the same "
         "model with the rig's 40 Hz hold) <= 7.4e-6, amplitude 6.3e-6; measured <= 1.75e-5; tolerance 5.7x. "
         "The boom's own mode: measured <= 4.6e-4 against a budget of <= 2.7e-4, 2e-4 unexplained; checked "
         "to 1e-3.",
         _boom_lateral),
)

CASE_NAMES: tuple[str, ...] = tuple(c.name for c in CASES)


def case(name: str) -> Case:
    for c in CASES:
        if c.name == name:
            return c
    raise ValueError(f"unknown validation case {name!r}; cases are {', '.join(CASE_NAMES)}")
