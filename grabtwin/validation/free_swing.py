"""Free swing of the grab with slew and luff held: the twin's pendulum test.

The carriage and the boom are held by a stiff PD hold (20 Hz, critically
damped): its stiffness seen at the boom tip is ~1e4 times the pendulum's
restoring stiffness, so it shifts the swing frequency by a few 1e-5
(measured -3e-5 at 5 m, -1.4e-5 at 15 m; grabtwin.validation.rig holds
harder where a case needs it), and it stays inside the explicit step's
stability limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import (
    MechanicalModel,
    ModelOptions,
)
from grabtwin.validation.pendulum import HangingGrab
from grabtwin.validation.rig import Pose, luff_hold, run_rig, slew_hold

HOLD_BANDWIDTH_HZ = 20.0


@dataclass(frozen=True)
class SwingRecord:
    time_s: np.ndarray
    grab_com_m: np.ndarray  # (n, 3) world frame
    model: MechanicalModel


def hanging_grab(model: MechanicalModel, plane: str) -> HangingGrab:
    """Closed-form model of this twin's rope and grab, at the static stretch.
    plane 'tangential' swings across the boom (about the grab's x axis),
    'radial' along it (about y)."""
    inertia = {"tangential": model.grab.inertia.ixx, "radial": model.grab.inertia.iyy}[plane]
    return HangingGrab(
        rope_length_m=model.cable_length_m + model.static_stretch_m(),
        rope_mass_per_m=model.segment.mass_kg / model.segment_length_m,
        grab_mass_kg=model.grab.mass_kg,
        com_below_attachment_m=-model.grab.com_m[2],
        grab_inertia_kg_m2=inertia,
        gravity_m_s2=model.gravity_m_s2,
    )


def free_swing(
    datasheet: Datasheet,
    cable_length_m: float,
    *,
    backend: str,
    duration_s: float,
    luff_rad: float,
    swing_rad: tuple[float, float] = (0.02, 0.0),
    timestep_s: float = 2e-3,
    options: ModelOptions = ModelOptions(bending_damping_ratio=0.0),
    sample_every: int = 5,
) -> SwingRecord:
    """Free swing from a straight rope-and-grab deflection, slew and luff held
    (grabtwin.validation.rig's default holds, HOLD_BANDWIDTH_HZ)."""
    rec = run_rig(datasheet, cable_length_m, Pose(luff_rad, swing_rad=swing_rad), backend=backend,
                  duration_s=duration_s, timestep_s=timestep_s, options=options,
                  slew=slew_hold(HOLD_BANDWIDTH_HZ), luff=luff_hold(HOLD_BANDWIDTH_HZ), sample_every=sample_every)
    return SwingRecord(rec.time_s, rec.grab_com_m, rec.model)
