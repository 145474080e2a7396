"""Couple a supplier's slew-drive FMU to the twin through a mapping file.

    python examples/couple_supplier_fmu.py [OUT_DIR]

The supplier's drive (supplier_slew_drive.py beside this script) speaks
workshop units (bar, litres, cm3/rev, %, deg/s, kN.m), names its variables
its own way and has a linear valve. It is packaged here as an FMI 2.0
co-simulation FMU with pythonfmu (``pip install pythonfmu``; part of
grabtwin's test extras), a mapping file says which variable carries which
twin signal in which unit (format: grabtwin/fmu_bridge/mapping.py), and the
bundled sample is replayed with that FMU as the slew drive. The same
mapping works on the command line:

    grabtwin simulate DATASHEET LOG --hydraulics slew --slew-mapping OUT_DIR/supplier_slew.toml --out sim.csv

OUT_DIR (default: a temporary directory, removed at the end) receives the
FMU, the mapping and the simulated log.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import grabtwin
from grabtwin.calibrate.main_job import sample_files

SLAVE = Path(__file__).resolve().with_name("supplier_slew_drive.py")

# FMU variable <- twin signal (inputs), twin signal <- FMU variable (outputs),
# FMU parameter <- datasheet key or twin value; each with the FMU's unit.
MAPPING = """\
[fmu]
path = "{fmu}"  # relative to this file

[inputs]
valve = {{ variable = "u_valve", unit = "%" }}
rate = {{ variable = "w_carriage", unit = "deg/s" }}

[outputs]
effort = {{ variable = "T_out", unit = "kN.m" }}

[outputs.pressures]
p_slew_a = {{ variable = "pA", unit = "bar" }}
p_slew_b = {{ variable = "pB", unit = "bar" }}

[parameters]
n_mot = {{ key = "slew_drive.motors" }}
Disp_ccm = {{ key = "slew_drive.motor_displacement_m3", scale = 1e6 }}
i_gear = {{ key = "slew_drive.gear_ratio" }}
eta = {{ key = "slew_drive.mech_efficiency" }}
V_l = {{ key = "slew_drive.line_volume_m3", scale = 1e3 }}
beta_bar = {{ key = "slew_drive.bulk_modulus_pa", unit = "bar" }}
p_sup_bar = {{ key = "slew_drive.supply_pressure_pa", unit = "bar" }}
p_tank_bar = {{ key = "slew_drive.tank_pressure_pa", unit = "bar" }}
# The supplier's linear valve, in l/s at 100 %, sized to pass what the
# datasheet's valve passes unloaded: Q_rated * sqrt((p_s - p_t) / 2 / dp_rated)
# = 3.58 Q_rated for this machine.
Kq_lps = {{ key = "slew_drive.valve_rated_flow_m3_s", scale = 3577.7 }}
pA0_bar = {{ twin = "p_slew_a", unit = "bar" }}
pB0_bar = {{ twin = "p_slew_b", unit = "bar" }}
"""


def build_fmu(dest: Path) -> Path:
    """Package the supplier's slave with pythonfmu (in a subprocess, as a supplier's toolchain would)."""
    src = dest / "src"
    src.mkdir(parents=True, exist_ok=True)
    shutil.copy(SLAVE, src / SLAVE.name)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(src / SLAVE.name), "-d", str(dest)],
                   check=True, capture_output=True, text=True)
    (fmu,) = dest.glob("*.fmu")
    return fmu


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fmu = build_fmu(out)
    mapping = out / "supplier_slew.toml"
    mapping.write_text(MAPPING.format(fmu=fmu.name), encoding="utf-8")
    print(f"built {fmu.name}; mapping {mapping.name}")

    datasheet_path, log_path = sample_files("sample-01-slew90-L05")
    ds = grabtwin.load_datasheet(datasheet_path)
    log = grabtwin.read_log(log_path)
    options = grabtwin.ReplayOptions(backend="mujoco", hydraulics="slew", fmus=grabtwin.FmuMappings(slew=mapping))
    result = grabtwin.replay(ds, log, options)
    grabtwin.write_log(out / "simulated.csv", result.columns)

    cols = result.columns
    moving = log.time < 18.0  # the slew; afterwards the grab swings out
    rms = math.degrees(math.sqrt(np.mean((cols["slew_angle"][moving] - log["slew_angle"][moving]) ** 2)))
    dp = (cols["p_slew_a"] - cols["p_slew_b"]) / 1e5
    print(f"replayed {result.simulated_time_s:.0f} s with the supplier's FMU as the slew drive "
          f"in {result.wall_time_s:.1f} s ({result.backend})")
    print(f"slew tracking during the slew: {rms:.3f} deg RMS; p_a - p_b {dp.min():.1f} .. {dp.max():.1f} bar; "
          f"torque up to {np.abs(cols['slew_torque']).max() / 1e3:.1f} kN.m")
    print(f"wrote {out / 'simulated.csv'}")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        with tempfile.TemporaryDirectory(prefix="grabtwin-example-") as tmp:
            main(Path(tmp))
