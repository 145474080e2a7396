"""grabtwin compare: both engines replay the same log from the same URDF and
produce the same oscillation components; the command writes its artefacts
and fails when an engine is broken."""

from __future__ import annotations

import json

import pytest
from conftest import SAMPLE_DIR, SAMPLES

from grabtwin.cli import main
from grabtwin.spectra import Component
from grabtwin.validation.compare import MATCH_GATE, match_components


def _args(name: str, out, *extra: str) -> list[str]:
    return ["compare", str(SAMPLE_DIR / f"{name}.toml"), str(SAMPLE_DIR / f"{name}.csv"), "--out", str(out), *extra]


@pytest.mark.parametrize("name", SAMPLES)
def test_engines_agree_on_every_swing_mode_of_the_samples(name, tmp_path, capsys):
    assert main(_args(name, tmp_path)) == 0
    data = json.loads((tmp_path / "compare.json").read_text())
    assert data["passed"] is True and data["hydraulics"] == "none"
    swing = [(signal, p) for signal, s in data["comparison"].items() for p in s["pairs"]
             if p["label"].startswith("swing mode")]
    # The fundamental is found in every signal, both planes.
    assert {signal for signal, p in swing if p["label"] == "swing mode 1"} == {
        "slew_dp", "luff_piston", "grab_tangential", "grab_radial"}
    for signal, p in swing:
        # The engines integrate the same model to round-off, and each grab is
        # read at its joints' state. Measured on the three samples: swing
        # modes <= 2.4e-11 (grab_radial mode 2; 1.5e-11 in grab_tangential).
        assert abs(p["frequency_deviation"]) < 1e-10, (signal, p)
    # Every matched component, the weak ones included, whose estimates
    # amplify the round-off: 3.3e-9 .. 1.45e-8 (sample-02) from one run of
    # the suite to another (the last digits of the engines' arithmetic).
    assert data["max_frequency_deviation"] < 5e-8
    # Per backend and signal: the components themselves.
    for backend in ("pybullet", "mujoco"):
        assert data["components"][backend]["slew_dp"][0]["frequency_hz"] > 0.0
    assert (tmp_path / "spectra.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "swing mode 1" in out and "compare: passed" in out


def test_broken_engine_fails_the_comparison(monkeypatch, tmp_path, capsys):
    """PyBullet's spherical joints keep their default motors (the trap the
    backend switches off): the rope joints resist the swing, the frequency
    moves by ~8 % and components appear that MuJoCo does not have."""
    import grabtwin.backends.pybullet.backend as bullet

    real = bullet.pb.setJointMotorControlMultiDofArray

    def forgetful(*args, **kwargs):
        if len(args) > 2 and args[2] == bullet.pb.POSITION_CONTROL:
            return None
        return real(*args, **kwargs)

    monkeypatch.setattr(bullet.pb, "setJointMotorControlMultiDofArray", forgetful)
    assert main(_args("sample-01-slew90-L05", tmp_path)) == 1
    data = json.loads((tmp_path / "compare.json").read_text())
    assert data["passed"] is False and data["failures"]
    assert data["max_frequency_deviation"] > 0.01
    assert "compare: FAILED" in capsys.readouterr().out


def test_a_tighter_tolerance_than_the_engines_agree_to_fails(tmp_path):
    # The same run with a tolerance below the measured deviation (since both
    # engines' grab is read at its joints' state, the weakest components
    # differ by ~1.6e-10) must fail: the check is live.
    assert main(_args("sample-01-slew90-L05", tmp_path, "--tolerance", "1e-11")) == 1


@pytest.mark.parametrize("bad", ["0", "-0.01", "1.5", "abc"])
def test_bad_tolerance_is_bad_input(bad, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(_args("sample-01-slew90-L05", tmp_path, "--tolerance", bad))
    assert exc.value.code == 2
    assert "--tolerance" in capsys.readouterr().err


def test_missing_log_is_bad_input(tmp_path, capsys):
    code = main(["compare", str(SAMPLE_DIR / "sample-01-slew90-L05.toml"), str(tmp_path / "missing.csv"),
                 "--out", str(tmp_path)])
    assert code == 2
    assert "missing.csv" in capsys.readouterr().err


def _c(f: float, a: float = 1.0) -> Component:
    return Component(frequency_hz=f, amplitude=a, damping_ratio=0.01, snr_db=30.0)


def test_matching_is_one_to_one_by_frequency_within_the_gate():
    a = [_c(0.168), _c(0.46), _c(0.77), _c(1.08)]
    b = [_c(0.77), _c(0.169), _c(0.62), _c(0.46)]
    pairs, left_a, left_b = match_components(a, b)
    assert pairs == [(0, 1), (1, 3), (2, 0)]
    # 1.08 and 0.62 are 54 % apart: beyond the gate, both unmatched.
    assert left_a == [3] and left_b == [2]
    assert abs(1.08 - 0.62) / 0.85 > MATCH_GATE
    # Each component is used once even when two crowd one partner.
    pairs, left_a, left_b = match_components([_c(0.168), _c(0.170)], [_c(0.169)])
    assert len(pairs) == 1 and len(left_a) == 1 and not left_b
    assert match_components([], [_c(0.1)]) == ([], [], [0])
