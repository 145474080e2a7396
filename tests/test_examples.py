"""The scripts in examples/ run as a user runs them (a fresh interpreter,
an output directory), each within a time bound, and leave what they say.

Bounds are generous (wall times on the 2-core development machine:
calibrate_sample ~9 s, replay_both_engines ~4 s, couple_supplier_fmu ~3 s);
they catch a hang, they do not measure.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TIME_BOUND_S = 180


def run_example(name: str, out: Path) -> str:
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), str(out)], capture_output=True, text=True,
                          timeout=TIME_BOUND_S, cwd=out.parent)
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    assert "Traceback" not in proc.stderr
    return proc.stdout


def test_calibrate_sample(tmp_path):
    out = tmp_path / "calibration"
    printed = run_example("calibrate_sample.py", out)
    assert "calibrating 4 factor(s) against 1 log(s)" in printed
    assert "lhs 8 runs + refinement 4" in printed
    fids = next(l for l in printed.splitlines() if l.startswith("FID "))
    initial, calibrated = float(fids.split()[1]), float(fids.split()[-2])
    assert calibrated > initial
    for name in ("calibrated.toml", "result.json", "runs.sqlite", "fid_design.png"):
        assert (out / name).is_file(), name


def test_replay_both_engines(tmp_path):
    out = tmp_path / "replay"
    printed = run_example("replay_both_engines.py", out)
    assert "pybullet: 80 s simulated" in printed and "mujoco: 80 s simulated" in printed
    assert "compare passed" in printed
    for name in ("simulated-pybullet.csv", "simulated-mujoco.csv", "compare.json", "spectra.png"):
        assert (out / name).is_file(), name


def test_couple_supplier_fmu(tmp_path):
    out = tmp_path / "supplier"
    printed = run_example("couple_supplier_fmu.py", out)
    assert "with the supplier's FMU as the slew drive" in printed
    assert (out / "SupplierSlew.fmu").is_file() and (out / "supplier_slew.toml").is_file()
    from grabtwin.io.machine_log import read_log

    sim = read_log(out / "simulated.csv")
    assert sim.has("valve_slew") and sim.has("p_slew_a")


@pytest.mark.parametrize("name", ["calibrate_sample.py", "replay_both_engines.py", "couple_supplier_fmu.py"])
def test_examples_are_documented(name):
    text = (EXAMPLES / name).read_text(encoding="utf-8")
    assert text.startswith('"""') and f"python examples/{name}" in text
