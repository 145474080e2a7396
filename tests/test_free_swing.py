"""Free swing, slew and luff held, no damping: both engines against the
closed-form heavy-rope + rigid-grab pendulum (grabtwin.validation.pendulum)."""

from __future__ import annotations

import math

import pytest

from conftest import sample
from grabtwin.model.parameters import ModelOptions, mechanical_model
from grabtwin.twin.machine import BACKENDS
from grabtwin.validation.fit import fit_damped_modes
from grabtwin.validation.free_swing import free_swing, hanging_grab
from grabtwin.validation.pendulum import HangingGrab, swing_frequencies_hz

UNDAMPED = ModelOptions(bending_damping_ratio=0.0)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("cable_length_m", [2.0, 5.0, 15.0])
def test_swing_frequency_and_amplitude_match_the_closed_form(backend, cable_length_m):
    ds, _ = sample("sample-01-slew90-L05")
    model = mechanical_model(ds, cable_length_m, UNDAMPED)
    f_ref = swing_frequencies_hz(hanging_grab(model, "tangential"), 2)
    periods = 20
    rec = free_swing(ds, cable_length_m, backend=backend, duration_s=(periods + 0.5) / f_ref[0],
                     luff_rad=math.radians(64), swing_rad=(0.02, 0.0), options=UNDAMPED)
    # A straight rope-and-grab deflection excites both swing modes; fit both.
    fund, second = fit_damped_modes(rec.time_s, rec.grab_com_m[:, 1], f_ref)
    # Measured (both engines alike): mode 1 -5.9e-5 (2 m) .. -4.1e-5 (15 m),
    # mode 2 -7.9e-5 (2 m), +7.6e-6 (5 m), +5.9e-5 (15 m): the swing's
    # amplitude (-theta^2 / 16 = -2.5e-5 at 0.02 rad), the 20 Hz hold's
    # finite stiffness and the 2 ms step. Tolerance 1.5e-4: 1.9x the largest.
    assert fund.frequency_hz == pytest.approx(f_ref[0], rel=1.5e-4)
    assert second.frequency_hz == pytest.approx(f_ref[1], rel=1.5e-4)
    # No damping in the model: the engines' integrators must not add any.
    # Measured loss over 20 periods 8.6e-5 (2 m) .. 2.0e-5 (15 m), the fit's;
    # PyBullet's default link damping loses > 10 % (test below).
    assert fund.amplitude_ratio(periods / f_ref[0]) >= 0.9997


def test_closed_form_reduces_to_known_pendulums():
    # Massless rope, point mass: the simple pendulum of length L + c.
    simple = HangingGrab(5.0, 0.0, 1000.0, 2.0, 0.0, 9.81)
    assert swing_frequencies_hz(simple, 1)[0] == pytest.approx(math.sqrt(9.81 / 7.0) / (2 * math.pi), rel=1e-12)
    # A vanishingly light rope converges to the massless double pendulum.
    heavy = HangingGrab(5.0, 1e-6, 10000.0, 3.0, 2e4, 9.81)
    light = HangingGrab(5.0, 0.0, 10000.0, 3.0, 2e4, 9.81)
    assert swing_frequencies_hz(heavy, 2) == pytest.approx(swing_frequencies_hz(light, 2), rel=1e-6)
    # A heavier rope lowers the swing frequency slightly (its mass hangs
    # higher than the grab's): the continuum solution sees it.
    ropey = HangingGrab(5.0, 50.0, 10000.0, 3.0, 2e4, 9.81)
    assert swing_frequencies_hz(ropey, 1)[0] != pytest.approx(swing_frequencies_hz(light, 1)[0], rel=1e-4)


def test_pybullet_default_damping_left_on_fails_the_amplitude_check(monkeypatch):
    """The amplitude check above can fail: with PyBullet's default link
    damping (0.04 /s) left on, as a backend that forgot the trap would, the
    swing loses far more than 1 % in 20 periods."""
    import grabtwin.backends.pybullet.backend as bullet

    real = bullet.pb.changeDynamics

    def forgetful(*args, **kwargs):
        kwargs.pop("linearDamping", None)
        kwargs.pop("angularDamping", None)
        return real(*args, **kwargs)

    monkeypatch.setattr(bullet.pb, "changeDynamics", forgetful)
    ds, _ = sample("sample-01-slew90-L05")
    model = mechanical_model(ds, 5.0, UNDAMPED)
    f_ref = swing_frequencies_hz(hanging_grab(model, "tangential"), 2)
    rec = free_swing(ds, 5.0, backend="pybullet", duration_s=20.5 / f_ref[0], luff_rad=math.radians(64),
                     options=UNDAMPED)
    fund, _ = fit_damped_modes(rec.time_s, rec.grab_com_m[:, 1], f_ref)
    assert fund.amplitude_ratio(20 / f_ref[0]) < 0.9
