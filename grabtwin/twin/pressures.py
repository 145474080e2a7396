"""Pressure equivalents of actuator efforts, through the drive data.

With ideal drives (``--hydraulics none``, and the luff drive under
``--hydraulics slew``) nothing computes pressures, so the twin reports the
pressures a drive would need to deliver the torque or force it applied; the
FMU drives report their own chamber pressures instead. The drive geometry
here (displacement per radian, piston and annulus areas) is also what the
FMU drives' controllers and the validation references use. Each drive gives
one load pressure; how it splits into the two chamber pressures is a modelling
choice, stated here:

* slew: p_a - p_b = 2 pi tau / (motors D i eta). A symmetric, critically
  centred valve keeps p_a + p_b = p_s + p_t at steady state (Merritt,
  *Hydraulic Control Systems*, 1967, sec. 5.2), so the two ports sit
  symmetrically about the mean of supply and tank pressure.
* luff: the cylinder force F = tau / r(luff) along the cylinder line; the
  rod chamber is taken at tank pressure (the boom load always pushes on the
  piston side in a DWHG) and the piston pressure carries the load:
  p_piston = (F / n + p_t A_rod) / A_piston.
"""

from __future__ import annotations

import math

import numpy as np

from grabtwin.io.datasheet import Datasheet, LuffDrive, SlewDrive
from grabtwin.model.luff_geometry import lever_arm_m


def slew_displacement_m3_per_rad(drive: SlewDrive) -> float:
    """Oil the motors swallow per radian of carriage rotation, D_m = motors D i / (2 pi)."""
    return drive.motors * drive.motor_displacement_m3 * drive.gear_ratio / (2.0 * math.pi)


def slew_pressures_pa(drive: SlewDrive, torque_nm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dp = np.asarray(torque_nm) / (slew_displacement_m3_per_rad(drive) * drive.mech_efficiency)
    mean = 0.5 * (drive.supply_pressure_pa + drive.tank_pressure_pa)
    return mean + 0.5 * dp, mean - 0.5 * dp


def piston_area_m2(drive: LuffDrive) -> float:
    return 0.25 * math.pi * drive.piston_diameter_m**2


def annulus_area_m2(drive: LuffDrive) -> float:
    return 0.25 * math.pi * (drive.piston_diameter_m**2 - drive.rod_diameter_m**2)


def luff_pressures_pa(ds: Datasheet, torque_nm, luff_rad) -> tuple[np.ndarray, np.ndarray]:
    drive = ds.luff_drive
    force = np.asarray(torque_nm) / lever_arm_m(ds, luff_rad)
    p_rod = np.full_like(force, drive.tank_pressure_pa, dtype=float)
    p_piston = (force / drive.cylinders + p_rod * annulus_area_m2(drive)) / piston_area_m2(drive)
    return p_piston, p_rod
