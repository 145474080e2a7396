"""The validation suite (grabtwin validate): every case passes on both
engines, its report is written, the closed forms it rests on reduce to
their textbook limits, and a broken engine makes it fail."""

from __future__ import annotations

import json
import math

import pytest

from grabtwin.cli import main
from grabtwin.model.parameters import mechanical_model
from grabtwin.validation import references as ref
from grabtwin.validation.cases import CASE_NAMES, sample_datasheet
from grabtwin.validation.chain import carriage_modes_hz, chain_modes_hz, twin_chain
from grabtwin.validation.free_swing import hanging_grab
from grabtwin.validation.pendulum import swing_frequencies_hz
from grabtwin.validation.rig import UNDAMPED


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("validation-report")
    code = main(["validate", "--out", str(out)])
    return code, json.loads((out / "validation.json").read_text()), (out / "validation.md").read_text()


def test_every_case_passes_on_both_engines(report):
    code, data, _ = report
    failed = [f"{r['case']}: {r['label']}: {r['quantity']}: {r['error']} (tol {r['tolerance']}) {r['problems']}"
              for c in data["cases"] for r in c["rows"] if not r["passed"]]
    assert not failed, "\n".join(failed)
    assert code == 0 and data["passed"] is True
    assert [c["name"] for c in data["cases"]] == list(CASE_NAMES)
    assert set(data["backends"]) == {"pybullet", "mujoco"}


def test_each_check_has_a_source_a_justified_tolerance_and_both_engines(report):
    _, data, md = report
    for c in data["cases"]:
        assert c["source"] and c["tolerance_note"] and c["rows"], c["name"]
        for r in c["rows"]:
            assert set(r["measured"]) == {"pybullet", "mujoco"}
            # Tolerances are set from measured errors with a margin: no check
            # may pass by orders of magnitude of slack on the frequency rows.
            assert r["tolerance"] <= 1e-3, r
        assert f"`{c['name']}`" in md and c["source"] in md
    assert "| case | quantity | reference | PyBullet | MuJoCo |" in md


def test_the_engines_agree_with_each_other_far_inside_the_tolerances(report):
    _, data, _ = report
    for c in data["cases"]:
        for r in c["rows"]:
            e = r["error"]
            # Same URDF, same force laws, same integrator family, each grab
            # read at its joints' state: measured <= 3.9e-10 (slew_hydraulic,
            # 20 m), <= 1e-10 on every other row; bound 2.6x.
            assert abs(e["pybullet"] - e["mujoco"]) < 1e-9, r


def test_the_budget_explains_the_measured_frequency_errors(report):
    """The error budget is not decoration: on the frequency rows its terms
    add up to the measured error within 2.5e-5 (what is left is the
    mode-coupling the estimates do not model)."""
    _, data, _ = report
    for c in data["cases"]:
        for r in c["rows"]:
            if r["budget"] and r["unit"] == "Hz":
                predicted = sum(r["budget"].values())
                assert abs(r["error"]["mujoco"] - predicted) < 2.5e-5, r


def test_closed_forms_reduce_to_their_limits():
    g = 9.81
    # Compound body on a string: I -> 0 is the simple pendulum of L + c,
    # L -> 0 the compound pendulum about the hook.
    f1, _ = ref.string_and_body_hz(5.0, 1000.0, 2.0, 1e-9, g)
    assert f1 == pytest.approx(ref.simple_pendulum_hz(7.0, g), rel=1e-9)
    f1, _ = ref.string_and_body_hz(1e-9, 1000.0, 2.0, 500.0, g)
    assert f1 == pytest.approx(math.sqrt(1000 * g * 2 / (500 + 1000 * 4)) / (2 * math.pi), rel=1e-6)
    # It is the massless limit of the heavy-rope closed form.
    from grabtwin.validation.pendulum import HangingGrab

    assert list(ref.string_and_body_hz(5.0, 1e4, 3.0, 2e4, g)) == pytest.approx(
        swing_frequencies_hz(HangingGrab(5.0, 0.0, 1e4, 3.0, 2e4, g), 2), rel=1e-12)
    # Pendulum on a boom hinged sideways: a massless boom is the pendulum on
    # a spring K / a^2 in series, a stiff one the simple pendulum; the boom's
    # own mode tends to sqrt(K / J) on a long pendulum, whose mass hangs
    # still above its own swing frequency.
    f1, _ = ref.pendulum_on_hinged_boom_hz(1e-9, 1e8, 18.0, 1e4, 9.0, g)
    assert 2 * math.pi * f1 == pytest.approx(1 / math.sqrt(9.0 / g + 1e4 * 18.0**2 / 1e8), rel=1e-9)
    f1, _ = ref.pendulum_on_hinged_boom_hz(1e6, 1e15, 18.0, 1e4, 9.0, g)
    assert f1 == pytest.approx(ref.simple_pendulum_hz(9.0, g), rel=1e-6)
    _, f2 = ref.pendulum_on_hinged_boom_hz(1e6, 1e8, 18.0, 1e4, 1e6, g)
    assert 2 * math.pi * f2 == pytest.approx(math.sqrt(1e8 / 1e6), rel=1e-5)
    # Bar with end mass: Rayleigh's m/3 for a light bar.
    assert ref.bar_with_end_mass_hz(1e7, 10.0, 1e4) == pytest.approx(
        math.sqrt(1e7 / (1e4 + 10.0 / 3.0)) / (2 * math.pi), rel=1e-7)
    # Rotating pendulum: Omega = 0 is the simple pendulum, R = 0 and small
    # Omega the Foucault splitting sqrt(g/l) +- Omega.
    alpha, slow, fast = ref.rotating_pendulum(8.0, 9.0, 0.0, g)
    assert alpha == 0.0 and slow == pytest.approx(fast) == pytest.approx(ref.simple_pendulum_hz(8.0, g))
    om = 1e-3
    _, slow, fast = ref.rotating_pendulum(8.0, 0.0, om, g)
    w0 = math.sqrt(g / 8.0)
    assert 2 * math.pi * slow == pytest.approx(w0 - om, rel=1e-6)
    assert 2 * math.pi * fast == pytest.approx(w0 + om, rel=1e-6)
    # The conical pendulum's equilibrium balances gravity and centrifugal force.
    alpha, _, _ = ref.rotating_pendulum(8.0, 9.0, 0.1, g)
    assert math.tan(alpha) * g == pytest.approx(0.01 * (9.0 + 8.0 * math.sin(alpha)), rel=1e-12)


def test_the_hanging_loads_apparent_mass_reduces_to_its_limits_and_is_the_chains_continuum():
    """The Merritt case's reference: the heavy rope and rigid grab driven at
    the sheave (references.hanging_apparent_mass_kg)."""
    g = 9.81
    # Slowly driven, the whole hanging mass follows the support.
    assert ref.hanging_apparent_mass_kg(5.0, 30.0, 1e4, 3.0, 2e4, g, 1e-5) == pytest.approx(1e4 + 150.0, rel=1e-9)
    # A point mass on a massless string: the pendulum of length L + c,
    # m_app = m / (1 - w^2 / w0^2) (negative above w0).
    w0 = math.sqrt(g / 7.0)
    for w in (0.5, 2.0):
        assert ref.hanging_apparent_mass_kg(5.0, 0.0, 1e4, 2.0, 0.0, g, w) == pytest.approx(
            1e4 / (1.0 - (w / w0) ** 2), rel=1e-12)
    # A vanishing rope mass is the massless string's limit.
    assert ref.hanging_apparent_mass_kg(5.0, 1e-6, 1e4, 3.0, 2e4, g, 1.0) == pytest.approx(
        ref.hanging_apparent_mass_kg(5.0, 0.0, 1e4, 3.0, 2e4, g, 1.0), rel=1e-5)
    # The twin's chain hung from the carriage converges to it: the Merritt
    # frequency of the sample's slew drive at 20 m, 2 -> 16 segments:
    # 2.8e-5 -> 3.2e-7 from the continuum's.
    from grabtwin.model.parameters import ModelOptions, tip_position_m
    from grabtwin.twin.pressures import slew_displacement_m3_per_rad
    from grabtwin.validation.cases import LUFF_RAD, lossless_slew, slew_axis_inertia_kg_m2

    ds = lossless_slew(sample_datasheet())
    sd = ds.slew_drive
    k_h = ref.hydraulic_stiffness_nm_rad(displacement_m3_rad=slew_displacement_m3_per_rad(sd),
                                         bulk_modulus_pa=sd.bulk_modulus_pa, line_volume_m3=sd.line_volume_m3)
    errors = []
    for segments in (2, 16):
        model = mechanical_model(ds, 20.0, ModelOptions(segments=segments, bending_damping_ratio=0.0))
        j0, radius = slew_axis_inertia_kg_m2(model, LUFF_RAD), tip_position_m(model, LUFF_RAD)[0]
        modes = carriage_modes_hz(twin_chain(model, "tangential"), g, inertia_kg_m2=j0, stiffness_nm_rad=k_h,
                                  radius_m=radius)
        f_chain = float(modes[abs(modes - ref.merritt_hz(k_h, j0)).argmin()])
        hg = hanging_grab(model, "tangential")
        f_cont = ref.merritt_with_hanging_load_hz(
            k_h, j0, radius, lambda w: ref.hanging_apparent_mass_kg(
                hg.rope_length_m, hg.rope_mass_per_m, hg.grab_mass_kg, hg.com_below_attachment_m,
                hg.grab_inertia_kg_m2, g, w), f_chain)
        errors.append(f_chain / f_cont - 1.0)
    assert 1e-5 < errors[0] < 5e-5 and abs(errors[1]) < 1e-6


def test_twin_chain_converges_to_the_continuum_and_couples_to_the_carriage():
    ds = sample_datasheet()
    model = mechanical_model(ds, 20.0, UNDAMPED)
    chain = chain_modes_hz(twin_chain(model, "tangential"), 9.81)
    continuum = swing_frequencies_hz(hanging_grab(model, "tangential"), 2)
    assert chain[:2] == pytest.approx(continuum, rel=1e-4)
    # A stiff carriage leaves the swing modes alone; an infinitely soft one
    # (k = 0) has a zero mode.
    stiff = carriage_modes_hz(twin_chain(model, "tangential"), 9.81, inertia_kg_m2=1e6, stiffness_nm_rad=1e15,
                              radius_m=9.0)
    assert stiff[:2] == pytest.approx(chain[:2], rel=1e-6)
    free = carriage_modes_hz(twin_chain(model, "tangential"), 9.81, inertia_kg_m2=1e6, stiffness_nm_rad=0.0,
                             radius_m=9.0)
    assert free[0] == pytest.approx(0.0, abs=1e-6)


def test_staggered_coupling_prediction():
    x = 2 * math.pi * 1e-3
    assert ref.staggered_coupling_shift(2 * math.pi, 1e-3) == pytest.approx(x * x / 24, rel=1e-3)


def _break_pybullet(monkeypatch, what: str) -> None:
    import grabtwin.backends.pybullet.backend as bullet

    if what == "default damping":
        real = bullet.pb.changeDynamics

        def forgetful(*args, **kwargs):
            kwargs.pop("linearDamping", None)
            kwargs.pop("angularDamping", None)
            return real(*args, **kwargs)

        monkeypatch.setattr(bullet.pb, "changeDynamics", forgetful)
    else:  # the spherical joints' default motors left on
        real = bullet.pb.setJointMotorControlMultiDofArray

        def forgetful(*args, **kwargs):
            if len(args) > 2 and args[2] == bullet.pb.POSITION_CONTROL:
                return None
            return real(*args, **kwargs)

        monkeypatch.setattr(bullet.pb, "setJointMotorControlMultiDofArray", forgetful)


def test_default_damping_left_on_fails_the_suite(monkeypatch, tmp_path, capsys):
    """0.04 /s of link damping barely moves a frequency (by zeta^2 / 2), but
    the swing decays: the damping checks, whose reference is exactly 0,
    catch it; only the broken engine is off."""
    _break_pybullet(monkeypatch, "default damping")
    assert main(["validate", "--out", str(tmp_path), "--case", "simple_pendulum"]) == 1
    data = json.loads((tmp_path / "validation.json").read_text())
    assert data["passed"] is False
    bad = [r for c in data["cases"] for r in c["rows"] if not r["passed"]]
    assert any("damping ratio" in r["quantity"] for r in bad), bad
    for r in bad:
        assert abs(r["error"]["mujoco"]) <= r["tolerance"] < abs(r["error"]["pybullet"])
    assert "validate: FAILED" in capsys.readouterr().out


def test_default_joint_motors_left_on_fail_the_suite_and_the_rest_still_runs(monkeypatch, tmp_path, capsys):
    """PyBullet's spherical joints keep their default motors: the light rope
    of the point-like grab fights them and the step diverges. The case is
    reported as not finished, the next case still runs, exit 1."""
    _break_pybullet(monkeypatch, "default spherical motors")
    args = ["validate", "--out", str(tmp_path), "--case", "simple_pendulum", "--case", "axial_bounce"]
    assert main(args) == 1
    data = json.loads((tmp_path / "validation.json").read_text())
    by_name = {c["name"]: c for c in data["cases"]}
    assert by_name["simple_pendulum"]["passed"] is False
    assert "SimulationDiverged" in by_name["simple_pendulum"]["error"]
    assert by_name["axial_bounce"]["rows"]
    assert "did not finish" in capsys.readouterr().out


def test_unknown_case_is_bad_input(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["validate", "--case", "no_such_case"])
    assert exc.value.code == 2
    assert "no_such_case" in capsys.readouterr().err
