"""The grabtwin command line: exit codes, one-line errors, artefacts."""

from __future__ import annotations

import subprocess
import sys
from xml.etree import ElementTree as ET

import pytest

from conftest import SAMPLE_DIR
from grabtwin.cli import main
from grabtwin.io.machine_log import read_log

DS = str(SAMPLE_DIR / "sample-01-slew90-L05.toml")
LOG = str(SAMPLE_DIR / "sample-01-slew90-L05.csv")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "grabtwin.cli", *args], capture_output=True, text=True)


def test_urdf_command_writes_a_loadable_model(tmp_path):
    out = tmp_path / "m.urdf"
    assert main(["urdf", DS, "--cable-length", "20", "--out", str(out), "--segments", "3"]) == 0
    joints = [j.get("name") for j in ET.parse(out).getroot().findall("joint")]
    assert joints.count("rope_0") == 1 and "rope_2" in joints and "rope_3" not in joints


def test_simulate_command_writes_a_log_in_the_same_format(tmp_path):
    out = tmp_path / "sim.csv"
    proc = run_cli("simulate", DS, LOG, "--out", str(out), "--backend", "mujoco")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    sim, rec = read_log(out), read_log(LOG)
    assert sim.n_samples == rec.n_samples
    for col in ("slew_angle", "luff_angle", "cable_length", "p_slew_a", "p_slew_b",
                "p_luff_piston", "p_luff_rod", "grab_x", "grab_y", "grab_z"):
        assert sim.has(col), col


@pytest.mark.parametrize("args, needle", [
    (["simulate", "missing.toml", LOG, "--out", "x.csv"], "missing.toml"),
    (["simulate", DS, "missing.csv", "--out", "x.csv"], "missing.csv"),
    (["urdf", DS, "--cable-length", "500", "--out", "x.urdf"], "length_max_m"),
    (["simulate", DS, LOG, "--out", "x.csv", "--backend", "ode"], "invalid choice"),
    (["urdf", DS, "--cable-length", "-3", "--out", "x.urdf"], "must be > 0"),
])
def test_bad_input_exits_2_with_one_line(args, needle, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "grabtwin.cli", *args], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 or "usage:" in proc.stderr  # argparse prints usage + one error line
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bad_datasheet_names_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(open(DS).read().replace("mass_kg = 11500.0", "mass_kg = -1.0"))
    proc = run_cli("urdf", str(bad), "--cable-length", "5", "--out", str(tmp_path / "x.urdf"))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1
    assert "bad.toml" in proc.stderr and "[grab] mass_kg" in proc.stderr


@pytest.mark.parametrize("command", ["urdf", "simulate"])
def test_help(command):
    proc = run_cli(command, "--help")
    assert proc.returncode == 0 and "usage: grabtwin " + command in proc.stdout


# --- the contract's catch-all and its --debug --------------------------------------
def _stderr_lines(capsys):
    err = capsys.readouterr().err
    return err, [l for l in err.splitlines() if l.strip()]


def _break_write_urdf(monkeypatch):
    import grabtwin.model.urdf

    def broken(*args, **kwargs):
        raise RuntimeError("boom\nsecond line of the message")

    monkeypatch.setattr(grabtwin.model.urdf, "write_urdf", broken)


def test_an_unexpected_exception_is_one_line_and_exit_1(monkeypatch, tmp_path, capsys):
    _break_write_urdf(monkeypatch)
    rc = main(["urdf", DS, "--cable-length", "5", "--out", str(tmp_path / "x.urdf")])
    err, lines = _stderr_lines(capsys)
    assert rc == 1
    assert lines == ["grabtwin urdf: failed: unexpected RuntimeError: boom (rerun with --debug for the traceback)"]
    assert "Traceback" not in err


@pytest.mark.parametrize("where", ["before the command", "after the command"])
def test_debug_adds_the_traceback(where, monkeypatch, tmp_path, capsys):
    _break_write_urdf(monkeypatch)
    args = ["urdf", DS, "--cable-length", "5", "--out", str(tmp_path / "x.urdf")]
    rc = main(["--debug", *args] if where == "before the command" else [*args, "--debug"])
    err, lines = _stderr_lines(capsys)
    assert rc == 1
    assert lines[0] == "Traceback (most recent call last):"
    assert "in cmd_urdf" in err and "RuntimeError: boom" in err
    assert lines[-1] == "grabtwin urdf: failed: unexpected RuntimeError: boom"


def test_debug_keeps_the_exit_code_of_bad_input(tmp_path, capsys):
    rc = main(["--debug", "urdf", DS, "--cable-length", "500", "--out", str(tmp_path / "x.urdf")])
    err, lines = _stderr_lines(capsys)
    assert rc == 2 and "Traceback" in err
    assert lines[-1].startswith("grabtwin urdf: error:") and "length_max_m" in lines[-1]


def test_a_missing_parquet_log_is_named(tmp_path, capsys):
    missing = tmp_path / "missing.parquet"
    rc = main(["simulate", DS, str(missing), "--out", str(tmp_path / "x.csv")])
    _, lines = _stderr_lines(capsys)
    assert rc == 2 and len(lines) == 1
    assert lines[0].startswith(f"grabtwin simulate: error: {missing}: no such file")
    assert "None" not in lines[0]


def test_a_file_error_raised_with_only_a_message_prints_the_message(monkeypatch, tmp_path, capsys):
    """FileNotFoundError("...") has no filename and no strerror: the line is
    its message, never 'None: None'."""
    import grabtwin.io.machine_log

    def missing(path, **kwargs):
        raise FileNotFoundError(f"{path}: no such file")

    monkeypatch.setattr(grabtwin.io.machine_log, "read_log", missing)
    rc = main(["simulate", DS, "elsewhere.parquet", "--out", str(tmp_path / "x.csv")])
    _, lines = _stderr_lines(capsys)
    assert rc == 2
    assert lines == ["grabtwin simulate: error: elsewhere.parquet: no such file"]


@pytest.mark.parametrize("command", ["simulate", "calibrate", "compare", "live"])
@pytest.mark.parametrize("hydraulics, option, drive", [
    ("none", "--slew-mapping", "slew"),
    ("none", "--luff-mapping", "luff"),
    ("slew", "--luff-mapping", "luff"),
])
def test_a_mapping_for_a_drive_the_hydraulics_do_not_use_is_bad_input(command, hydraulics, option, drive,
                                                                     tmp_path, capsys):
    mapping = tmp_path / "supplier.toml"
    mapping.write_text("[fmu]\nbuiltin = 'slew_drive'\n")
    args = {"simulate": [DS, LOG, "--out", str(tmp_path / "x.csv")],
            "calibrate": [DS, LOG, "--out", str(tmp_path / "cal")],
            "compare": [DS, LOG, "--out", str(tmp_path / "cmp")],
            "live": [DS, "--listen", "127.0.0.1:0", "--out", str(tmp_path / "live"), "--duration", "1"]}[command]
    rc = main([command, *args, "--hydraulics", hydraulics, option, str(mapping)])
    err, lines = _stderr_lines(capsys)
    assert rc == 2, err
    needed = "slew or full" if drive == "slew" else "full"
    assert lines == [f"grabtwin {command}: error: {option} {mapping}: --hydraulics {hydraulics} does not simulate "
                     f"the {drive} drive as an FMU (it is an ideal drive), so the mapping would be ignored; "
                     f"use --hydraulics {needed}, or leave {option} out"]
    assert not any(p.exists() for p in (tmp_path / "x.csv", tmp_path / "cal", tmp_path / "cmp", tmp_path / "live"))


@pytest.mark.parametrize("hydraulics, slew, luff", [
    ("none", False, False), ("slew", True, False), ("full", True, True), ("full", False, True),
])
def test_mappings_the_hydraulics_use_are_accepted(hydraulics, slew, luff):
    import argparse

    from grabtwin.cli_args import check_mapping_arguments, replay_options

    args = argparse.Namespace(hydraulics=hydraulics, slew_mapping="s.toml" if slew else None,
                              luff_mapping="l.toml" if luff else None, segments=None)
    check_mapping_arguments(args)
    options = replay_options(args)
    assert (options.fmus.slew is not None, options.fmus.luff is not None) == (slew, luff)
