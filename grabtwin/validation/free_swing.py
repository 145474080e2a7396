"""Free swing of the grab with slew and luff held: the twin's pendulum test.

The carriage and the boom are held by a stiff PD hold (20 Hz, critically
damped): its stiffness seen at the boom tip is ~1e4 times the pendulum's
restoring stiffness, so it shifts the swing frequency by a few 1e-5
(measured -3e-5 at 5 m, -1.4e-5 at 15 m; grabtwin.validation.rig holds
harder where a case needs it), and it stays inside the explicit step's
stability limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import (
    MechanicalModel,
    ModelOptions,
    luff_inertia_about_pivot_kg_m2,
    slew_inertia_about_axis_kg_m2,
    static_luff_torque_nm,
)
from grabtwin.twin.machine import Twin
from grabtwin.validation.pendulum import HangingGrab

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
    with Twin(datasheet, cable_length_m, backend=backend, timestep_s=timestep_s, options=options) as twin:
        m = twin.model
        twin.place(0.0, luff_rad, swing_rad=swing_rad)
        w = 2.0 * math.pi * HOLD_BANDWIDTH_HZ
        j_slew = slew_inertia_about_axis_kg_m2(m, luff_rad)
        j_luff = luff_inertia_about_pivot_kg_m2(m)
        hold_luff = static_luff_torque_nm(m, luff_rad)
        n = int(round(duration_s / timestep_s))
        times, coms = [], []
        i_s, i_l = twin.i_slew, twin.i_luff
        for i in range(n + 1):
            st = twin.read()
            if i % sample_every == 0:
                times.append(i * timestep_s)
                coms.append(twin.grab_com())
                if i % (100 * sample_every) == 0:
                    twin.backend.check()
            tau_s = j_slew * (w * w * (0.0 - st.q[i_s]) - 2.0 * w * st.qd[i_s])
            tau_l = hold_luff + j_luff * (w * w * (luff_rad - st.q[i_l]) - 2.0 * w * st.qd[i_l])
            twin.step(st, tau_s, tau_l)
        twin.backend.check()
    return SwingRecord(np.array(times), np.array(coms), m)
