"""``grabtwin calibrate``: bad input, outputs, resume, changed inputs, failures.

The calibrations here are real (MuJoCo replays of sample-01) but tiny: one
factor, a 3-point design and 2 refinement evaluations, run in this process
(--workers 1), ~6 replays of a fraction of a second each. What they check is the command,
not the quality of the fit (tests/test_calibrate_acceptance.py does that);
the Python function under it is tested in tests/test_api.py.
"""

from __future__ import annotations

import json

import pytest
from conftest import SAMPLE_DIR

from grabtwin.cli import main
from grabtwin.io.datasheet import load_datasheet, with_values

DS = str(SAMPLE_DIR / "sample-01-slew90-L05.toml")
LOG = str(SAMPLE_DIR / "sample-01-slew90-L05.csv")
ONE_FACTOR = """
[factors."grab.com_below_attachment_m"]
low = 0.8
high = 1.6
relative = true
"""
TINY = ["--backend", "mujoco", "--runs", "3", "--refine", "2", "--workers", "1"]
RESULT_KEYS = {"fid", "fid_initial", "runs", "components", "parameters"}


@pytest.fixture
def factor_file(tmp_path):
    path = tmp_path / "factors.toml"
    path.write_text(ONE_FACTOR)
    return str(path)


def _one_line_error(capsys, rc, needle):
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert needle in lines[0] and lines[0].startswith("grabtwin calibrate: error:")
    assert "Traceback" not in err


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("case", [
    "missing datasheet", "missing log", "unknown factor", "factor file not TOML", "runs 0", "workers 0",
    "refine -1", "factorial explodes", "levels with lhs", "runs with factorial", "FMU-only factor",
    "log twice",
])
def test_bad_input_exits_2_with_one_line(case, tmp_path, capsys, factor_file):
    out = str(tmp_path / "out")
    args, needle = {
        "missing datasheet": ([str(tmp_path / "missing.toml"), LOG], "missing.toml"),
        "missing log": ([DS, str(tmp_path / "missing.csv")], "missing.csv"),
        "unknown factor": ([DS, LOG, "--factors", _write(tmp_path, "unknown.toml", '[factors."grab.mass_kgg"]\nlow = 1.0\nhigh = 2.0\n')],
                           "did you mean 'grab.mass_kg'"),
        "factor file not TOML": ([DS, LOG, "--factors", _write(tmp_path, "broken.toml", "[factors\n")], "not valid TOML"),
        "runs 0": ([DS, LOG, "--runs", "0"], "--runs must be >= 1 (got 0)"),
        "workers 0": ([DS, LOG, "--workers", "0"], "--workers must be >= 1"),
        "refine -1": ([DS, LOG, "--refine", "-1"], "--refine must be >= 0"),
        # The eleven default factors at 3 levels: 3^11 = 177147 replays.
        "factorial explodes": ([DS, LOG, "--design", "factorial", "--hydraulics", "full"],
                               "177147 runs, more than 1024"),
        "levels with lhs": ([DS, LOG, "--levels", "2"], "--levels applies to --design factorial only"),
        "runs with factorial": ([DS, LOG, "--design", "factorial", "--runs", "5"], "use --levels"),
        "FMU-only factor": ([DS, LOG, "--factors", _write(
            tmp_path, "fmu_only.toml", '[factors."slew_drive.bulk_modulus_pa"]\nlow = 0.5\nhigh = 2.0\nrelative = true\n')],
            "every factor (slew_drive.bulk_modulus_pa) cannot change the fidelity"),
        "log twice": ([DS, LOG, LOG], "given twice"),
    }[case]
    rc = main(["calibrate", *args, "--out", out])
    _one_line_error(capsys, rc, needle)
    assert not (tmp_path / "out" / "runs.sqlite").exists()  # nothing started


def test_bad_argument_type_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", DS, LOG, "--out", "x", "--design", "sobol"])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_calibrate_writes_its_outputs_resumes_and_refuses_changed_inputs(tmp_path, capsys, factor_file):
    out = tmp_path / "cal"
    args = ["calibrate", DS, LOG, "--out", str(out), "--factors", factor_file, *TINY]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "initial FID    0.8" in printed and "calibrated FID 0.9" in printed
    assert "f_real [Hz]  f_sim initial [Hz]  f_sim calibrated [Hz]  weight" in printed
    assert "slew_dp          0.1541" in printed  # the table row of the swing the issue quotes

    result = json.loads((out / "result.json").read_text())
    assert RESULT_KEYS <= set(result)
    assert result["runs"] == 1 + 3 + result["runs_by_phase"]["refine"] and result["runs_by_phase"]["refine"] <= 2
    assert result["fid"] >= result["fid_initial"]
    assert set(result["parameters"]) == {"initial", "calibrated"}
    assert set(result["parameters"]["calibrated"]) == {"grab.com_below_attachment_m"}
    for c in result["components"]:
        assert {"signal", "f_real_hz", "f_sim_hz", "weight"} <= set(c)
    assert sum(c["weight"] for c in result["components"]) == pytest.approx(1.0, abs=1e-9)
    # The longer pendulum the calibration found brings slew_dp's swing towards 0.1541 Hz.
    swing = max((c for c in result["components"] if c["signal"] == "slew_dp"), key=lambda c: c["weight"])
    assert abs(swing["f_sim_hz"] - swing["f_real_hz"]) < abs(swing["f_sim_initial_hz"] - swing["f_real_hz"])

    # calibrated.toml is a datasheet with exactly the calibrated value changed, and simulate takes it.
    calibrated = load_datasheet(out / "calibrated.toml")
    expected = with_values(load_datasheet(DS), result["parameters"]["calibrated"])
    assert calibrated.grab == expected.grab and calibrated.cable == expected.cable
    assert main(["simulate", str(out / "calibrated.toml"), LOG, "--out", str(tmp_path / "sim.csv"),
                 "--backend", "mujoco"]) == 0
    for name in result["outputs"]["plots"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert {"spectra_sample-01-slew90-L05.png", "fid_design.png"} <= set(result["outputs"]["plots"])
    capsys.readouterr()

    # Same command again: everything comes from the store.
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert f"resuming {result['runs']} stored run(s)" in printed
    again = json.loads((out / "result.json").read_text())
    assert again["timing"]["runs_executed_now"] == 0
    assert (again["fid"], again["parameters"], again["components"]) == (
        result["fid"], result["parameters"], result["components"])

    # Another design in the same store: refused, with the way out named.
    rc = main([*args, "--seed", "1"])
    _one_line_error(capsys, rc, "--fresh")
    # ... and --fresh starts over.
    assert main([*args, "--seed", "1", "--fresh", "--refine", "0"]) == 0
    fresh = json.loads((out / "result.json").read_text())
    assert fresh["timing"]["runs_executed_now"] == fresh["runs"] == 4


def test_help():
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "--help"])
    assert exc.value.code == 0


def test_an_unexpected_error_is_one_line_exit_1_and_debug_shows_the_traceback(monkeypatch, tmp_path, capsys):
    from grabtwin.calibrate.objective import ReplayObjective

    def broken(self):
        raise RuntimeError("the spectra went missing")

    monkeypatch.setattr(ReplayObjective, "recorded", broken)
    args = ["calibrate", DS, LOG, "--out", str(tmp_path / "cal"), *TINY]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert [l for l in err.splitlines() if l.strip()] == [
        "grabtwin calibrate: failed: unexpected RuntimeError: the spectra went missing "
        "(rerun with --debug for the traceback)"]
    assert main([*args, "--debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last):" in err and "in broken" in err
    assert err.rstrip().splitlines()[-1] == "grabtwin calibrate: failed: unexpected RuntimeError: the spectra went missing"


def test_every_run_failing_is_exit_1_and_an_interrupt_is_130(monkeypatch, tmp_path, capsys, factor_file):
    import grabtwin.calibrate.calibration as calibration

    args = ["calibrate", DS, LOG, "--out", str(tmp_path / "cal"), "--factors", factor_file, *TINY]

    def all_failed(*a, **k):
        raise calibration.CalibrationError("runs.sqlite: all 4 evaluations failed; first error: boom")

    monkeypatch.setattr(calibration, "run_calibration", all_failed)
    assert main(args) == 1
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "grabtwin calibrate: failed: runs.sqlite: all 4 evaluations failed; first error: boom")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(calibration, "run_calibration", interrupted)
    assert main(args) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"grabtwin calibrate: interrupted; {tmp_path / 'cal' / 'runs.sqlite'} keeps the finished runs, "
        "rerun the same command to resume")


def test_the_main_jobs_design_is_what_the_command_text_says():
    """grabtwin/calibrate/command.py: 4 of the 11 default factors with ideal
    drives, so 1 + 40 design + at most 40 refinement replays."""
    from grabtwin.calibrate.api import DEFAULT_REFINE_PER_FACTOR, DEFAULT_RUNS_PER_FACTOR, REFINE_STARTS
    from grabtwin.calibrate.api import resolve_factors
    from grabtwin.calibrate.main_job import sample_files

    ds_path, _ = sample_files()
    factors, dropped = resolve_factors(load_datasheet(ds_path), None, "none", None)
    assert (len(factors), len(dropped)) == (4, 7)
    assert DEFAULT_RUNS_PER_FACTOR * len(factors) == 40 == DEFAULT_REFINE_PER_FACTOR * len(factors)
    assert REFINE_STARTS == 2
    text = (SAMPLE_DIR.parents[1] / "calibrate" / "command.py").read_text()
    assert "4 default factors" in text and "1 initial + 40\ndesign" in text and "at most 40 refinement" in text
