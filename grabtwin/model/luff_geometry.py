"""Mast-cylinder geometry of the luffing drive (spec/datasheet.md, "Geometry
conventions"): in the upper-carriage x-z plane with the boom pivot at the
origin, the rod pin sits at boom_attach_m (cos luff, sin luff) and the base
pin at (base_x_m, base_z_m); the cylinder force acts along base -> rod pin.

Functions take scalars or arrays of luff angles.
"""

from __future__ import annotations

import math

import numpy as np

from grabtwin.io.datasheet import Datasheet


def _rod_pin_and_axis(ds: Datasheet, luff_rad):
    ld = ds.luff_drive
    px = ld.boom_attach_m * np.cos(luff_rad)
    pz = ld.boom_attach_m * np.sin(luff_rad)
    dx, dz = px - ld.base_x_m, pz - ld.base_z_m
    length = np.hypot(dx, dz)
    if not np.all(length > 0.0):
        raise ValueError(f"{ds.source}: [luff_drive] rod pin coincides with the base pin at luff {luff_rad!r} rad")
    return px, pz, dx / length, dz / length, length


def cylinder_length_m(ds: Datasheet, luff_rad):
    """Mast cylinder length, base pin to rod pin."""
    return _rod_pin_and_axis(ds, luff_rad)[4]


def stroke_m(ds: Datasheet, luff_rad):
    """Cylinder stroke: its length minus the length at luff_min."""
    return cylinder_length_m(ds, luff_rad) - cylinder_length_m(ds, math.radians(ds.boom.luff_min_deg))


def stroke_max_m(ds: Datasheet) -> float:
    """Stroke between luff_min and luff_max."""
    value = float(stroke_m(ds, math.radians(ds.boom.luff_max_deg)))
    if not value > 0.0:
        raise ValueError(
            f"{ds.source}: [luff_drive] base_x_m, base_z_m, boom_attach_m give a cylinder that does not "
            f"lengthen from luff_min_deg to luff_max_deg (stroke {value!r} m)"
        )
    return value


def lever_arm_m(ds: Datasheet, luff_rad):
    """Moment arm of the cylinder force about the boom pivot: raising torque =
    force * lever_arm_m. It equals d(cylinder length)/d(luff), so
    stroke_rate = lever_arm_m * luff_rate (power balance)."""
    px, pz, ux, uz, _ = _rod_pin_and_axis(ds, luff_rad)
    return px * uz - pz * ux


class LuffKinematics:
    """Scalar stroke and lever arm for the simulation's per-step path, where
    numpy's per-call overhead on single floats would cost more than the
    physics step. Same formulas as above, with math on floats."""

    __slots__ = ("_a", "_bx", "_bz", "_l0")

    def __init__(self, ds: Datasheet):
        ld = ds.luff_drive
        self._a, self._bx, self._bz = ld.boom_attach_m, ld.base_x_m, ld.base_z_m
        self._l0 = float(cylinder_length_m(ds, math.radians(ds.boom.luff_min_deg)))

    def __call__(self, luff_rad: float) -> tuple[float, float]:
        """(stroke [m], lever arm [m]) at this luff angle."""
        px, pz = self._a * math.cos(luff_rad), self._a * math.sin(luff_rad)
        dx, dz = px - self._bx, pz - self._bz
        length = math.hypot(dx, dz)
        return length - self._l0, (px * dz - pz * dx) / length
