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
