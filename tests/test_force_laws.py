"""The passive force laws the twin adds to the URDF (grabtwin/twin/forces.py),
each pinned by its analytic effect on both engines, through the Twin API:

* slew-ring Coulomb friction: the carriage coasting with no drive
  decelerates linearly at F / J and stops, tanh-regularised over
  FRICTION_SMOOTHING_RAD_S (closed form below);
* slew-ring viscous damping: the coasting rate decays as exp(-c t / J);
* bending damping between rope segments: the damping ratio of the
  segments' rocking mode, against the linearised damped chain of the twin's
  own rope (grabtwin.validation.chain with the dampers between its links).

Each check is also run against the law with its sign flipped and with a
factor 2, which it must reject: the checks can fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg

from conftest import sample
from grabtwin.backends.base import SimulationDiverged
from grabtwin.io.datasheet import with_values
from grabtwin.model.parameters import (
    ModelOptions,
    luff_inertia_about_pivot_kg_m2,
    slew_inertia_about_axis_kg_m2,
    static_luff_torque_nm,
    tip_position_m,
)
from grabtwin.twin import forces
from grabtwin.twin.machine import BACKENDS, Twin
from grabtwin.validation.cases import slew_axis_inertia_kg_m2
from grabtwin.validation.chain import chain_matrices, twin_chain
from grabtwin.validation.fit import fit_damped_modes
from grabtwin.validation.rig import PdHold

LUFF_RAD = math.radians(64.0)
HOLD_HZ = 40.0
EPS = forces.FRICTION_SMOOTHING_RAD_S

_real_slew_resistance = forces.slew_resistance_nm
_real_bending_matrix = forces.bending_damping_matrix


def _flipped_friction(rate, friction, damping):
    return _real_slew_resistance(rate, -friction, damping)


def _double_friction(rate, friction, damping):
    return _real_slew_resistance(rate, 2.0 * friction, damping)


def _flipped_damping(rate, friction, damping):
    return _real_slew_resistance(rate, friction, -damping)


def _double_damping(rate, friction, damping):
    return _real_slew_resistance(rate, friction, 2.0 * damping)


# --- the slew ring ----------------------------------------------------------------


def coasting_machine(friction_nm: float, damping_nm_s: float):
    """The sample machine with the slew ring's friction and damping given,
    the carriage at the datasheet's largest inertia (1e8 kg m^2) and the
    hanging load at its lightest grab (1 t; ropes and their axial stiffness
    scaled with it, which keeps the rope's modes and the step where they
    were): (m_grab + m_rope) R^2 is then 8e-4 of J, so the carriage coasts
    as one rigid inertia J = carriage and boom about the slew axis +
    (m_grab + m_rope) R^2, the grab following the tip."""
    ds, _ = sample("sample-01-slew90-L05")
    s = 1000.0 / ds.grab.mass_kg
    return with_values(ds, {
        "grab.mass_kg": s * ds.grab.mass_kg,
        "cable.linear_density_kg_m": s * ds.cable.linear_density_kg_m,
        "cable.axial_stiffness_n": s * ds.cable.axial_stiffness_n,
        "upper_carriage.slew_inertia_kg_m2": 1e8,
        "upper_carriage.slew_friction_nm": friction_nm,
        "upper_carriage.slew_damping_nm_s": damping_nm_s,
    })


def coast(backend: str, friction_nm: float, damping_nm_s: float, rate0: float, duration_s: float):
    """The carriage started at ``rate0`` with no slew effort, the boom held
    at 40 Hz: (t, slew rate, J)."""
    ds = coasting_machine(friction_nm, damping_nm_s)
    with Twin(ds, 5.0, backend=backend, options=ModelOptions(bending_damping_ratio=0.0)) as twin:
        m = twin.model
        luff = PdHold(luff_inertia_about_pivot_kg_m2(m), HOLD_HZ, feedforward=static_luff_torque_nm(m, LUFF_RAD))
        twin.place(0.0, LUFF_RAD, slew_rate=rate0)
        n = round(duration_s / twin.timestep_s)
        rate = np.empty(n + 1)
        for k in range(n):
            s = twin.read()
            rate[k] = s.qd[twin.i_slew]
            twin.step(s, 0.0, luff(0.0, s.q[twin.i_luff], s.qd[twin.i_luff], LUFF_RAD, 0.0))
        rate[n] = twin.read().qd[twin.i_slew]
        twin.backend.check()  # a diverged run is an error, never a result
        radius = tip_position_m(m, LUFF_RAD)[0]
        inertia = slew_axis_inertia_kg_m2(m, LUFF_RAD) + (m.rope_mass_kg + m.grab.mass_kg) * radius**2
        return twin.timestep_s * np.arange(n + 1), rate, inertia


def coulomb_coast_rad_s(t, rate0, friction_nm, inertia_kg_m2):
    """J w' = -F tanh(w / eps) integrates in closed form:
    sinh(w / eps) = sinh(w0 / eps) exp(-F t / (J eps)); for w >> eps it is
    the linear w0 - F t / J, and it stops at t = w0 J / F (in log form: no
    overflow)."""
    x = math.log(math.sinh(rate0 / EPS)) - friction_nm * t / (inertia_kg_m2 * EPS)
    return EPS * np.arcsinh(np.exp(np.minimum(x, 700.0)))


RATE0 = 0.05  # rad/s, a slew's speed
FRICTION_NM = 1e6  # F / J = 0.01 rad/s^2: it stops in 5 s
DAMPING_NM_S = 2.5e6  # c / J = 0.025 /s
# Measured (both engines, identical): the rate against the closed form to
# 7.6e-6 rad/s over the whole coast (1.5e-4 of w0), the deceleration over
# the linear part -2.5e-4 relative to F / J (the grab lags the tip: its
# (m_grab + m_rope) R^2 is 8e-4 of J); one second after the stop the rate
# stays below 7.9e-7 rad/s. A regularisation ten times wider would put the
# rate 4e-3 rad/s off the closed form at the stop (w = 0.48 eps there).
COULOMB_RATE_ATOL = 2e-5
COULOMB_SLOPE_RTOL = 1e-3
COULOMB_STOPPED_RAD_S = 2e-6


def coulomb_errors(backend):
    t, rate, inertia = coast(backend, FRICTION_NM, 0.0, RATE0, 8.0)
    expected = coulomb_coast_rad_s(t, RATE0, FRICTION_NM, inertia)
    t_stop = RATE0 * inertia / FRICTION_NM
    linear = t < 0.8 * t_stop
    slope = np.polyfit(t[linear], rate[linear], 1)[0]
    after = t > t_stop + 1.0
    return (float(np.max(np.abs(rate - expected))), float(slope / (-FRICTION_NM / inertia) - 1.0),
            float(np.max(np.abs(rate[after]))))


@pytest.mark.parametrize("backend", BACKENDS)
def test_coulomb_friction_stops_the_coasting_carriage_linearly(backend):
    worst, slope_error, residual = coulomb_errors(backend)
    assert worst < COULOMB_RATE_ATOL
    assert abs(slope_error) < COULOMB_SLOPE_RTOL
    # It stops and stays stopped (the tanh's slope, F / eps, holds it).
    assert residual < COULOMB_STOPPED_RAD_S


@pytest.mark.parametrize("mutant", [_flipped_friction, _double_friction], ids=["sign", "factor 2"])
def test_a_wrong_friction_law_fails_the_coulomb_check(monkeypatch, mutant):
    monkeypatch.setattr(forces, "slew_resistance_nm", mutant)
    worst, slope_error, _ = coulomb_errors("mujoco")
    assert worst > 100 * COULOMB_RATE_ATOL and abs(slope_error) > 100 * COULOMB_SLOPE_RTOL


# Measured (both engines, identical): the decay rate -5.3e-6 relative to
# c / J, the rate within 2.4e-5 relative of w0 exp(-c t / J) over 20 s.
VISCOUS_RATE_RTOL = 1e-5
VISCOUS_CURVE_RTOL = 5e-5


def viscous_errors(backend):
    t, rate, inertia = coast(backend, 0.0, DAMPING_NM_S, RATE0, 20.0)
    decay = -np.polyfit(t, np.log(rate), 1)[0]
    curve = RATE0 * np.exp(-DAMPING_NM_S * t / inertia)
    return float(decay / (DAMPING_NM_S / inertia) - 1.0), float(np.max(np.abs(rate / curve - 1.0)))


@pytest.mark.parametrize("backend", BACKENDS)
def test_viscous_damping_decays_the_coasting_rate_exponentially(backend):
    decay_error, curve_error = viscous_errors(backend)
    assert abs(decay_error) < VISCOUS_RATE_RTOL
    assert curve_error < VISCOUS_CURVE_RTOL


@pytest.mark.parametrize("mutant", [_flipped_damping, _double_damping], ids=["sign", "factor 2"])
def test_a_wrong_damping_law_fails_the_viscous_check(monkeypatch, mutant):
    monkeypatch.setattr(forces, "slew_resistance_nm", mutant)
    decay_error, _ = viscous_errors("mujoco")
    assert abs(decay_error) > 0.9


# --- a slew ring that sticks (Dahl) -------------------------------------------------


def test_the_dahl_step_is_exact_however_the_motion_is_cut():
    """Dahl's law integrated over a monotonic step in closed form: turning by
    theta in one step or in a thousand gives the same torque, the loading
    curve F_c (1 - exp(-sigma theta / F_c)); standing still keeps it."""
    fc, sigma = 1e6, 1e10
    whole = forces.dahl_friction_nm(0.0, 3e-4, fc, sigma)
    cut = 0.0
    for _ in range(1000):
        cut = forces.dahl_friction_nm(cut, 3e-7, fc, sigma)
    assert whole == pytest.approx(fc * (1.0 - math.exp(-3.0)), rel=1e-15)
    assert cut == pytest.approx(whole, rel=1e-12)
    assert forces.dahl_friction_nm(whole, 0.0, fc, sigma) == whole
    # Reversed, it unloads along the stiffer branch and reverses through zero.
    back = forces.dahl_friction_nm(whole, -1e-5, fc, sigma)
    assert back == pytest.approx(-fc + (whole + fc) * math.exp(-0.1), rel=1e-15)


def test_the_dahl_loop_dissipates_its_closed_form():
    """A carriage turned back and forth by +-A on the ring, in small steps,
    settles on the symmetric loop between +-F_c tanh(sigma A / F_c), whose
    area per cycle is 4 A F_c - 2 (F_c^2 / sigma)(1 + tanh(sigma A / F_c))
    (1 - exp(-2 sigma A / F_c)); for A >> F_c / sigma a rectangle of
    4 A F_c, as the recorded Δp_slew draws (benchmarks/slew_stiction.py)."""
    fc, sigma, amplitude = 1e6, 1e10, 5e-4
    angle = amplitude * np.cos(np.linspace(0.0, 6.0 * 2.0 * math.pi, 60001))
    friction = np.empty_like(angle)
    f = 0.0
    for k in range(1, len(angle)):
        f = forces.dahl_friction_nm(f, angle[k] - angle[k - 1], fc, sigma)
        friction[k] = f
    last = slice(50000, 60001)  # the sixth cycle
    f_last = friction[last]
    area = float(np.sum(0.5 * (f_last[1:] + f_last[:-1]) * np.diff(angle[last])))  # the work against the ring
    r = math.tanh(sigma * amplitude / fc)
    closed = 4.0 * amplitude * fc - 2.0 * fc**2 / sigma * (1.0 + r) * (1.0 - math.exp(-2.0 * sigma * amplitude / fc))
    # Measured: -6.6e-8 relative (the trapezoid sum over 1e4 steps a cycle);
    # the loop's tips at F_c tanh(sigma A / F_c) to 4e-16.
    assert area == pytest.approx(closed, rel=5e-7)
    assert np.max(np.abs(friction[last])) == pytest.approx(fc * r, rel=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_sticking_ring_holds_a_torque_below_its_breakaway(backend):
    """Half the breakaway torque on the carriage, no drive: ramped up
    smoothly over 32 of the ring's periods, then held 10 s. On the sticking
    ring the carriage turns by the loading curve's -(F_c / sigma) ln(1/2)
    and all but stays; the regularised Coulomb ring creeps at the rate where
    F_c tanh(w / eps) = T, eps atanh(1/2) = 0.55 mrad/s, which is how the
    twin's carriage gave to the swing's torque where the real one holds
    (benchmarks/slew_stiction.py)."""
    from grabtwin.validation.cases import _ring_run, point_like, sample_datasheet, sticking_ring

    machine = point_like(sample_datasheet())
    ds = sticking_ring(machine)
    fc, sigma = ds.upper_carriage.slew_friction_nm, ds.upper_carriage.slew_friction_stiffness_nm_rad
    ramp = 32.0 / 1.589  # s: 32 periods of the ring's 1.589 Hz (the validation case slew_ring)

    def torque(t: float) -> float:
        return 0.5 * fc * (0.5 - 0.5 * math.cos(math.pi * min(t, ramp) / ramp))

    t, sticking = _ring_run(ds, backend, ramp + 10.0, torque=torque)
    _, sliding = _ring_run(sticking_ring(machine, sticking=False), backend, ramp + 10.0, torque=torque)
    held = t >= ramp
    curve = -(fc / sigma) * math.log(0.5)
    # Measured: +2.5e-4 off the curve at the ramp's end (its lag); then the
    # ramp's residual ringing ratchets the ring on, +4.9e-3 of the curve in
    # 10 s (Dahl's law drifts under a vibrating load),
    # 3.3e-8 rad/s, 6.0e-5 of the sliding ring's creep (which is eps atanh(1/2)
    # to 2.4e-7).
    assert abs(sticking[held][0] / curve - 1.0) < 5e-4
    creep = np.polyfit(t[held], sliding[held], 1)[0]
    assert creep == pytest.approx(EPS * math.atanh(0.5), rel=1e-5)
    drift = np.polyfit(t[held], sticking[held], 1)[0]
    assert 0.0 <= drift < 2e-4 * creep


# --- bending damping --------------------------------------------------------------


BEND_CABLE_M = 15.0  # two segments of 7.5 m
KINK_RAD = 0.01  # the lower segment turned against the upper at rope_1
BEND_DURATION_S = 4.0  # 20 periods of the 4.9 Hz rocking mode, which loses e^-4 of it


def damped_chain_modes(model):
    """Eigenvalues (Im > 0, ascending) of the twin's planar chain with its
    bending dampers: a torque -c (theta_j' - theta_{j-1}') between links j-1
    and j at each inter-segment joint (not the sheave's, not the hook's)."""
    links = twin_chain(model, "tangential")
    mass, stiff, _ = chain_matrices(links, model.gravity_m_s2)
    n = len(links)
    damp = np.zeros((n, n))
    for j in range(1, model.segments):
        e = np.zeros(n)
        e[j], e[j - 1] = 1.0, -1.0
        damp += model.bending_damping_nm_s * np.outer(e, e)
    state = np.block([[np.zeros((n, n)), np.eye(n)],
                      [-linalg.solve(mass, stiff), -linalg.solve(mass, damp)]])
    lam = linalg.eigvals(state)
    lam = lam[lam.imag > 0.0]
    return lam[np.argsort(lam.imag)]


def rocking_mode(backend: str, ratio: float):
    """The rope kinked at rope_1, slew and luff held at 40 Hz: the fitted
    rocking mode's damping ratio and the damped chain's."""
    ds, _ = sample("sample-01-slew90-L05")
    with Twin(ds, BEND_CABLE_M, backend=backend, options=ModelOptions(bending_damping_ratio=ratio)) as twin:
        m = twin.model
        assert m.segments == 2
        luff = PdHold(luff_inertia_about_pivot_kg_m2(m), HOLD_HZ, feedforward=static_luff_torque_nm(m, LUFF_RAD))
        slew = PdHold(slew_inertia_about_axis_kg_m2(m, LUFF_RAD), HOLD_HZ)
        twin.place(0.0, LUFF_RAD)
        twin.backend.set_state({}, {}, {"rope_1": (math.cos(0.5 * KINK_RAD), math.sin(0.5 * KINK_RAD), 0.0, 0.0)})
        joint = twin.backend.layout.spherical.index("rope_1")
        n = round(BEND_DURATION_S / twin.timestep_s)
        kink = np.empty(n)
        for k in range(n):
            s = twin.read()
            kink[k] = 2.0 * math.asin(twin.backend.spherical_quaternions()[joint, 1])
            twin.step(s, slew(0.0, s.q[twin.i_slew], s.qd[twin.i_slew], 0.0, 0.0),
                      luff(0.0, s.q[twin.i_luff], s.qd[twin.i_luff], LUFF_RAD, 0.0))
        twin.backend.check()
        t = twin.timestep_s * np.arange(n)
    lam = damped_chain_modes(m)
    # The two swing modes ride along as slow drifts (< 1 period here).
    fits = fit_damped_modes(t, kink, [float(x.imag) / (2.0 * math.pi) for x in lam])
    rock = fits[-1]
    return rock.decay_per_s / (2.0 * math.pi * rock.frequency_hz), float(-lam[-1].real / abs(lam[-1])), rock


# Measured (both engines, identical): rocking mode at 4.924 Hz (chain
# 4.917), damping ratio 0.032594 against the chain's 0.032563, +9.6e-4
# relative. (The 2 % the model is designed with is of one segment rocking
# about its joint on the bead stiffness 2T / l, grabtwin.model.parameters;
# in the coupled 2-segment chain that damper gives this mode 3.26 %.) With
# the damper off the fitted ratio is -1.9e-5 (the fit's, the chain's is 0).
BEND_ZETA_RTOL = 3e-3


@pytest.mark.parametrize("backend", BACKENDS)
def test_bending_damping_gives_the_rocking_mode_the_chains_damping_ratio(backend):
    zeta, zeta_chain, rock = rocking_mode(backend, ModelOptions().bending_damping_ratio)
    assert rock.frequency_hz == pytest.approx(4.917, rel=3e-3)
    assert zeta == pytest.approx(zeta_chain, rel=BEND_ZETA_RTOL)
    off, zeta_off, _ = rocking_mode(backend, 0.0)
    assert abs(zeta_off) < 1e-12 and abs(off) < 1e-4


@pytest.mark.parametrize("factor", [-1.0, 2.0], ids=["sign", "factor 2"])
def test_a_wrong_bending_damper_fails_the_rocking_check(monkeypatch, factor):
    """Doubled, the rocking mode's damping ratio doubles; sign-flipped, the
    damper feeds the light segments' fast local modes and the step diverges
    within a second (MuJoCo's own divergence warning, read by the backend)."""
    monkeypatch.setattr(forces, "bending_damping_matrix",
                        lambda c, mask: _real_bending_matrix(factor * c, mask))
    try:
        zeta, zeta_chain, _ = rocking_mode("mujoco", ModelOptions().bending_damping_ratio)
    except SimulationDiverged:
        assert factor < 0.0
        return
    assert abs(zeta / zeta_chain - 1.0) > 0.5
