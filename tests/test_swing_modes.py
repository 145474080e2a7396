"""The twin's swing modes by linearisation (grabtwin.twin.swing_modes) against
the twin's own free swing: both engines, the joints held by the ideal
drives' PIDs (as the replay and the live runtime hold them) with the slew
friction and damping and the default bending damping, fitted with
grabtwin.validation.fit. Then the frequency map's interpolation against the
direct linearisation, and the model pieces the frequencies rest on."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from grabtwin.io.datasheet import load_datasheet, with_values
from grabtwin.model.parameters import (
    ModelOptions,
    hanging_mass_kg,
    mechanical_model,
    tip_position_m,
)
from grabtwin.model.urdf import STRETCH
from grabtwin.twin.controller import Pid
from grabtwin.twin.drives import TorqueDrive
from grabtwin.twin.machine import BACKENDS, Twin
from grabtwin.twin.replay import ReplayOptions
from grabtwin.twin.swing_modes import (
    PLANES,
    SwingFrequencyMap,
    first_swing_frequencies_hz,
    ideal_drives,
    linear_swing_modes,
    plane_system,
    shortest_paid_out_m,
    stretch_at_rest_m,
)
from grabtwin.validation.chain import chain_modes_hz, twin_chain
from grabtwin.validation.fit import fit_damped_modes
from grabtwin.validation.free_swing import hanging_grab
from grabtwin.validation.pendulum import swing_frequencies_hz
from grabtwin.validation.rig import Pose, run_rig

DATA = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
DS = load_datasheet(DATA / "sample-01-slew90-L05.toml")
EXAMPLE = load_datasheet(Path(__file__).resolve().parent / "fixtures" / "example-machine.toml")
DT = 2e-3
# Small enough that the swing's amplitude shift (-theta^2 / 16 for a simple
# pendulum, both planes deflected at once) stays near 1e-6; at 0.01 rad the
# free swing came out 4e-5 slow at 5 m.
AMPLITUDE_RAD = 0.003
# Fitted over 3 periods of the slower plane after the first second, when the
# drive and bounce transients the start excites (0.4-7 Hz, damping ratios
# 0.06-0.8) have died out: fitted from t = 0 the radial swing at 5 m came
# out 1.3e-5 off; skipping 1 s, over 2, 3, 4 or 6 periods, it moves by < 4e-6.
SKIP_S = 1.0
PERIODS = 3.0
# Measured f_linear / f_free_swing - 1 from +1.1e-6 (40 m) to +5.4e-6 (5 m,
# 55 deg, tangential), the same on both engines to the digits printed, over
# L = 5, 15, 40 m x luff 55, 75 deg, both planes; what is left is the
# amplitude and the 2 ms step.
FREQ_TOL = 1e-5
# Measured |zeta_linear - zeta_fit| <= 8.1e-6 (zeta from -0.0068 to -0.0001).
ZETA_TOL = 3e-5
LENGTHS_M = (5.0, 15.0, 40.0)
LUFFS_DEG = (55.0, 75.0)


def _seeds(paid_out_m: float) -> dict[str, list[float]]:
    """Fit seeds from the closed-form continuum pendulum, not from the model
    under test."""
    model = mechanical_model(DS, paid_out_m)
    return {p: swing_frequencies_hz(hanging_grab(model, p), 2) for p in PLANES}


def _fit(t: np.ndarray, com: np.ndarray, paid_out_m: float) -> dict[str, tuple[float, float]]:
    """(frequency, damping ratio) of the first swing mode per plane: the grab
    swings tangentially in y and radially in x (the slew angle stays ~0)."""
    seeds = _seeds(paid_out_m)
    keep = t >= SKIP_S
    out = {}
    for plane, column in (("tangential", 1), ("radial", 0)):
        first = fit_damped_modes(t[keep], com[keep, column], seeds[plane])[0]
        out[plane] = (first.frequency_hz, first.decay_per_s / (2.0 * math.pi * first.frequency_hz))
    return out


def _duration_s(paid_out_m: float) -> float:
    return SKIP_S + PERIODS / min(s[0] for s in _seeds(paid_out_m).values())


@functools.cache
def free_swing(backend: str, cable_length_m: float, luff_deg: float, ds=DS) -> dict[str, tuple[float, float]]:
    """The twin's own free swing on the validation rig with the ideal drives'
    PIDs instead of the rig's 20 Hz hold, deflected in both planes at once
    (they decouple for small motion)."""
    luff = math.radians(luff_deg)
    drives = ideal_drives(ds, mechanical_model(ds, cable_length_m), luff)

    def slew(twin):
        return TorqueDrive(Pid(drives.slew, twin.timestep_s))

    def luff_drive(twin):
        return TorqueDrive(Pid(drives.luff, twin.timestep_s))

    rec = run_rig(ds, cable_length_m, Pose(luff, swing_rad=(AMPLITUDE_RAD, AMPLITUDE_RAD)), backend=backend,
                  duration_s=_duration_s(cable_length_m), timestep_s=DT, options=ModelOptions(),
                  slew=slew, luff=luff_drive, sample_every=10)
    return _fit(rec.time_s, rec.grab_com_m, cable_length_m)


@functools.cache
def hoisted_free_swing(backend: str, built_m: float, paid_out_m: float, luff_deg: float):
    """Free swing of a twin built at ``built_m`` with ``paid_out_m`` of rope
    paid out (Twin.set_paid_out_length), stepped as the replay steps it."""
    luff = math.radians(luff_deg)
    with Twin(DS, built_m, backend=backend, timestep_s=DT) as twin:
        model = twin.model
        drives = ideal_drives(DS, model, luff)
        twin.set_paid_out_length(paid_out_m)
        twin.place(0.0, luff, swing_rad=(AMPLITUDE_RAD, AMPLITUDE_RAD))
        # place() stretches the ropes for the built stiffness; start from
        # the axial rest at the paid-out one instead.
        twin.backend.set_state({STRETCH: stretch_at_rest_m(model, paid_out_m)})
        slew, luff_pid = Pid(drives.slew, DT), Pid(drives.luff, DT)
        i_s, i_l = twin.i_slew, twin.i_luff
        n = round(_duration_s(paid_out_m) / DT)
        times, coms = [], []
        state = twin.read()
        for i in range(n + 1):
            q, qd = state.q, state.qd
            tau_s, tau_l = slew(q[i_s], qd[i_s], 0.0, 0.0), luff_pid(q[i_l], qd[i_l], luff, 0.0)
            if i % 10 == 0:
                times.append(i * DT)
                coms.append(twin.grab_com())
            twin.step(state, tau_s, tau_l)
            state = twin.read()
        twin.backend.check()
    return _fit(np.array(times), np.array(coms), paid_out_m)


def _linear(cable_length_m: float, luff_deg: float, *, built_m: float | None = None, model=None, ds=DS):
    model = mechanical_model(ds, cable_length_m if built_m is None else built_m) if model is None else model
    luff = math.radians(luff_deg)
    modes = linear_swing_modes(model, luff, cable_length_m, drives=ideal_drives(ds, model, luff))
    return {p: modes.first(p) for p in PLANES}


# The samples' split of the radial and tangential swing (m g / k ~ 0.35 m).
COMPLIANT = with_values(DS, {"boom.lateral_stiffness_n_m": 3.2e5})


# -- against the twin's own free swing -----------------------------------------------

@pytest.mark.parametrize("luff_deg", LUFFS_DEG)
@pytest.mark.parametrize("cable_length_m", LENGTHS_M)
@pytest.mark.parametrize("backend", BACKENDS)
def test_first_swing_modes_match_the_twins_free_swing(backend, cable_length_m, luff_deg):
    fitted = free_swing(backend, cable_length_m, luff_deg)
    linear = _linear(cable_length_m, luff_deg)
    for plane in PLANES:
        f, zeta = fitted[plane]
        assert linear[plane].freq_hz == pytest.approx(f, rel=FREQ_TOL), plane
        # The drives' damping of the swing (>= 0, tests/test_passivity.py):
        # the damped eigenproblem has it.
        assert linear[plane].damping_ratio == pytest.approx(zeta, abs=ZETA_TOL), plane


@pytest.mark.parametrize("cable_length_m, luff_deg", [(5.0, 55.0), (40.0, 75.0)])
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_boom_that_bends_sideways_slows_the_tangential_swing_as_the_engines_swing(backend, cable_length_m,
                                                                                  luff_deg):
    # Measured f_linear / f_free_swing - 1 within 1.6e-6 on both engines.
    fitted = free_swing(backend, cable_length_m, luff_deg, COMPLIANT)
    linear = _linear(cable_length_m, luff_deg, ds=COMPLIANT)
    rigid = _linear(cable_length_m, luff_deg)
    for plane in PLANES:
        f, zeta = fitted[plane]
        assert linear[plane].freq_hz == pytest.approx(f, rel=FREQ_TOL), plane
        assert linear[plane].damping_ratio == pytest.approx(zeta, abs=ZETA_TOL), plane
    # Only the tangential swing leans on the boom sideways: 1.9 % slower at
    # 5 m, 0.4 % at 40 m; the radial one is the rigid boom's.
    assert linear["radial"].freq_hz == rigid["radial"].freq_hz
    assert linear["tangential"].freq_hz < (0.999 if cable_length_m > 20 else 0.985) * rigid["tangential"].freq_hz


def _added_length_per_compliance(ds, k: float, cable_length_m: float = 5.0) -> float:
    """How much longer the tangential pendulum gets (g / w^2, locked joints)
    per m g / k of the boom's sideways give under the hanging weight."""
    luff = math.radians(64.0)
    rigid = mechanical_model(ds, cable_length_m)
    f0 = linear_swing_modes(rigid, luff, drives=None).first("tangential").freq_hz
    model = mechanical_model(with_values(ds, {"boom.lateral_stiffness_n_m": k}), cable_length_m)
    f = linear_swing_modes(model, luff, drives=None).first("tangential").freq_hz
    added = ds.machine.gravity_m_s2 * (1.0 / (2 * math.pi * f) ** 2 - 1.0 / (2 * math.pi * f0) ** 2)
    return added / (hanging_mass_kg(rigid) * ds.machine.gravity_m_s2 / k)


def test_a_stiff_boom_adds_the_series_spring_to_the_pendulum():
    # A point mass on a string whose top sits on a spring k: 1 / w^2 =
    # l / g + m / k, the pendulum longer by m g / k. The twin's, with the
    # boom stiff (its own inertia and gravity's pull on it out of play):
    # measured 1 - 9e-6.
    from grabtwin.validation.cases import point_like

    assert _added_length_per_compliance(point_like(DS), 1e9) == pytest.approx(1.0, abs=1e-4)
    # The sample's grab hangs by its top and rocks: the tip's give reaches
    # the swing through the first mode's participation (0.929 at 5 m),
    # the same at any stiffness while the boom is stiff, ...
    stiff = _added_length_per_compliance(DS, 1e9)
    assert 0.90 < stiff < 0.95
    assert _added_length_per_compliance(DS, 1e8) == pytest.approx(stiff, rel=2e-4)
    # ... and 3.9 % more at 3.2e5 N/m, where the boom's mode (1.7 Hz) is no
    # longer far above the swing's (0.16 Hz) and gravity softens the hinge.
    assert _added_length_per_compliance(DS, 3.2e5) == pytest.approx(1.039 * stiff, rel=5e-3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_check_fails_without_the_closed_loop(backend):
    """What the closed loop is worth at 5 m, where it matters most: leaving
    it out misses the free swing by far more than the tolerance. (The slew
    friction's tanh slope as a damper is worth 3e-6 there since the drives
    hold the carriage at twice the references' bandwidth: below what a fit
    of the free swing resolves, so it is not checked.)"""
    fitted = free_swing(backend, 5.0, 55.0)
    model = mechanical_model(DS, 5.0)
    luff = math.radians(55.0)
    # Joints locked (the rig's stiff hold): the drives' compliance at the
    # tip is worth about -9e-4 tangential, -3.5e-3 radial.
    locked = linear_swing_modes(model, luff, drives=None)
    for plane in PLANES:
        assert abs(locked.first(plane).freq_hz / fitted[plane][0] - 1.0) > 50 * FREQ_TOL


# Paid out to at most twice the built length: the URDF's limits on the stretch
# joint are +-the built length, and MuJoCo enforces them (paid out to 30 m
# from 15 m the joint sits on its limit and the swing is 9e-4 fast).
@pytest.mark.parametrize("built_m, paid_out_m", [(15.0, 25.0), (15.0, 10.0)])
@pytest.mark.parametrize("backend", BACKENDS)
def test_hoisting_keeps_the_built_segments(backend, built_m, paid_out_m):
    """The live twin hoisted from its first length: the frequencies are
    those of the model built at the first length with only the stretch
    joint's rest length and the ropes' stiffness moved."""
    fitted = hoisted_free_swing(backend, built_m, paid_out_m, 55.0)
    hoisted = _linear(paid_out_m, 55.0, built_m=built_m)
    rebuilt = _linear(paid_out_m, 55.0)
    for plane in PLANES:
        f = fitted[plane][0]
        # Measured: +1.2e-6 .. +2.9e-6 on both engines.
        assert hoisted[plane].freq_hz == pytest.approx(f, rel=FREQ_TOL), plane
        # A model rebuilt at the new length (other segments, rope mass and
        # gains) is 6e-4 (25 m) and 3e-4 (10 m) away: the check tells them apart.
        assert abs(rebuilt[plane].freq_hz / f - 1.0) > 10 * FREQ_TOL, plane


# -- the frequency map -------------------------------------------------------------------

MACHINES = {"sample": DS, "example": EXAMPLE}
MAP_CASES = [("sample", b) for b in (1.0, 5.0, 15.0, 40.0, 100.0)] + [("example", b) for b in (3.0, 60.0, 120.0)]


@pytest.mark.parametrize("machine, built_m", MAP_CASES)
def test_map_interpolates_within_its_claim(machine, built_m):
    ds = MACHINES[machine]
    model = mechanical_model(ds, built_m)
    luff0 = math.radians(0.5 * (ds.boom.luff_min_deg + ds.boom.luff_max_deg))
    fmap = SwingFrequencyMap.for_twin(ds, model, luff0, ReplayOptions())
    assert fmap.built_from(model, ideal_drives(ds, model, luff0))
    lengths, luffs = np.array(fmap.cable_lengths_m), np.array(fmap.luffs_rad)
    # Cell centres (in log length and luff, the spline's worst places) and
    # the middles of the grid lines, plus random points.
    mid_l = np.sqrt(lengths[1:] * lengths[:-1])
    mid_a = 0.5 * (luffs[1:] + luffs[:-1])
    points = [(a, b) for a in mid_l for b in mid_a] + [(a, b) for a in mid_l[::3] for b in luffs[::3]]
    rng = np.random.default_rng(7)
    points += list(zip(np.exp(rng.uniform(*np.log(lengths[[0, -1]]), 20)), rng.uniform(*luffs[[0, -1]], 20)))
    worst = 0.0
    for length, luff in points:
        exact = first_swing_frequencies_hz(model, float(luff), float(length), drives=fmap.drives)
        got = fmap.at(float(length), float(luff))
        worst = max(worst, *(abs(g / e - 1.0) for g, e in zip(got, exact)))
    # The claim is 1e-4; measured worst 6.5e-6 (example machine built at
    # 1-3 m, one segment paid out to ~110 m at the top luff), 5.6e-6 on the
    # sample machine, < 3e-6 for models of two or more segments.
    assert worst < 1e-4
    # On the grid itself the map is the linearisation.
    exact = first_swing_frequencies_hz(model, luffs[2], lengths[3], drives=fmap.drives)
    assert fmap.at(lengths[3], luffs[2]) == pytest.approx(exact, rel=1e-12)


def test_map_covers_the_datasheet_ranges_and_clamps_outside():
    model = mechanical_model(DS, 5.0)
    fmap = SwingFrequencyMap.for_twin(DS, model, math.radians(64.0), ReplayOptions())
    lo, hi = math.radians(DS.boom.luff_min_deg), math.radians(DS.boom.luff_max_deg)
    assert fmap.cable_lengths_m[0] == pytest.approx(DS.cable.length_min_m, rel=1e-12)
    assert fmap.cable_lengths_m[-1] == pytest.approx(DS.cable.length_max_m, rel=1e-12)
    assert (fmap.luffs_rad[0], fmap.luffs_rad[-1]) == pytest.approx((lo, hi), rel=1e-12)
    assert fmap.covers(12.0, 1.0) and not fmap.covers(12.0, hi + 1e-3) and not fmap.covers(0.5, 1.0)
    # An end stop overshot, a rope longer than the range: the edge's figure.
    assert fmap.at(12.0, hi + 0.01) == fmap.at(12.0, hi)
    assert fmap.at(150.0, 1.0) == fmap.at(DS.cable.length_max_m, 1.0)
    # The map is of these drives: other gains give other figures.
    assert not fmap.built_from(model, ideal_drives(DS, model, math.radians(50.0)))


def test_map_and_modes_refuse_lengths_the_built_rope_cannot_hang_at():
    model = mechanical_model(DS, 40.0)  # four 10 m segments
    assert shortest_paid_out_m(model) == pytest.approx(30.0)
    fmap = SwingFrequencyMap.build(model, ideal_drives(DS, model, 1.0), cable_range_m=(1.0, 100.0))
    assert 30.0 < fmap.cable_lengths_m[0] < 30.1
    with pytest.raises(ValueError, match="folds its lowest rope link"):
        linear_swing_modes(model, 1.0, 25.0, drives=None)


# -- the model the frequencies rest on -------------------------------------------------

@pytest.mark.parametrize("cable_length_m", [2.0, 15.0, 40.0])
def test_locked_joints_give_the_validation_chain(cable_length_m):
    """With the joints locked the planes are the twin's rope chain hung from
    a fixed point: grabtwin.validation.chain, built independently."""
    # Undamped: the chain has no bending damping.
    model = mechanical_model(DS, cable_length_m, ModelOptions(bending_damping_ratio=0.0))
    modes = linear_swing_modes(model, 1.1, drives=None)
    for plane in PLANES:
        chain = chain_modes_hz(twin_chain(model, plane), model.gravity_m_s2)
        swing = [m.freq_hz for m in modes.of(plane)]
        assert swing == pytest.approx(list(chain[:len(swing)]), rel=1e-9)
        assert len(swing) == model.segments + 1
    # The bounce: the grab and the lower half segment on the ropes' spring.
    bounce = modes.of("radial", "bounce")[0].freq_hz
    moving = model.grab.mass_kg + model.rope_half.mass_kg
    assert bounce == pytest.approx(math.sqrt(model.axial_stiffness_n_m / moving) / (2 * math.pi), rel=1e-9)


def test_tangential_and_radial_differ_by_the_grabs_inertia():
    luff = math.radians(64.0)
    # A grab as thick as it is wide turns alike about x and y: with the
    # joints locked nothing else tells the planes apart.
    square = with_values(DS, {"grab.thickness_m": DS.grab.width_m})
    model = mechanical_model(square, 5.0)
    locked = linear_swing_modes(model, luff, drives=None)
    for order in (0, 1):
        assert locked.of("tangential")[order].freq_hz == pytest.approx(locked.of("radial")[order].freq_hz,
                                                                      rel=1e-12)
    # The sample grab (2.4 m wide, 0.79 m thick) turns harder across the
    # boom: its tangential modes are lower, by what the continuum closed
    # form says for the two inertias (to its rope discretisation, ~1e-5).
    model = mechanical_model(DS, 5.0)
    locked = linear_swing_modes(model, luff, drives=None)
    closed = {p: swing_frequencies_hz(hanging_grab(model, p), 2) for p in PLANES}
    for order in (0, 1):
        split = locked.of("tangential")[order].freq_hz / locked.of("radial")[order].freq_hz - 1.0
        expected = closed["tangential"][order] / closed["radial"][order] - 1.0
        assert split < -1e-3
        assert split == pytest.approx(expected, abs=2e-5)
    # With the drives the planes differ also by their joints (the luff
    # joint's PID yields more at the tip than the slew's): the measured free
    # swing carries both, see test_first_swing_modes_match_the_twins_free_swing.


def test_mode_shapes_are_per_metre_of_grab_swing():
    model = mechanical_model(DS, 15.0)
    luff = math.radians(64.0)
    drives = ideal_drives(DS, model, luff)
    modes = linear_swing_modes(model, luff, drives=drives)
    for plane, arm in (("tangential", tip_position_m(model, luff)[0]),
                       ("radial", model.boom_length_m * math.sin(luff))):
        first = modes.first(plane)
        assert (first.order, first.kind) == (1, "swing")
        system = plane_system(model, plane, luff, drives=drives)
        assert first.coordinates == system.coordinates
        assert complex(system.grab_row @ np.array(first.shape)) == pytest.approx(1.0, abs=1e-12)
        # The drive holds the rope's pull at the tip, ~ m_hang w^2 per metre
        # of swing, on its arm about the joint (the grab's rocking and the
        # carriage's own inertia make up the last 2 %).
        w = 2.0 * math.pi * first.freq_hz
        assert abs(first.effort_per_m) == pytest.approx(arm * hanging_mass_kg(model) * w * w, rel=0.05)
    locked = linear_swing_modes(model, luff, drives=None)
    assert all(m.effort_per_m == 0 for p in PLANES for m in getattr(locked, p))
