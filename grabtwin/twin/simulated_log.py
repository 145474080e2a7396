"""The core's recorded rows as a simulated machine log (spec/machine-log.md).

One translation for every client of the core: the replay turns a whole log's
rows into columns at once, the live runtime a few rows at a time.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import MechanicalModel, tip_position_m
from grabtwin.twin.pressures import luff_pressures_pa, slew_pressures_pa


def simulated_columns(ds: Datasheet, rows: Mapping[str, np.ndarray], *, slew_hydraulic: bool,
                      luff_hydraulic: bool) -> dict[str, np.ndarray]:
    """Machine-log columns from the core's rows (grabtwin.twin.core.Frames):
    a drive that is an FMU reports its own pressures and valve command, an
    ideal drive the pressure equivalents of its effort
    (grabtwin.twin.pressures) and no valve."""
    out = {name: values for name, values in rows.items() if name != "rope_stretch"}
    if not slew_hydraulic:
        out["p_slew_a"], out["p_slew_b"] = slew_pressures_pa(ds.slew_drive, out["slew_torque"])
        del out["valve_slew"]
    if not luff_hydraulic:
        out["p_luff_piston"], out["p_luff_rod"] = luff_pressures_pa(ds, out["luff_torque"], out["luff_angle"])
        del out["valve_luff"]
    return out


def swing_components(model: MechanicalModel, slew_rad, luff_rad, grab_x, grab_y) -> tuple[np.ndarray, np.ndarray]:
    """The grab's horizontal displacement from the vertical through the
    boom-tip sheave (spec/live-stream.md): tangential perpendicular to the
    boom's vertical plane, positive towards increasing slew angle; radial
    along the boom, positive away from the slew axis."""
    slew, luff = np.asarray(slew_rad, dtype=float), np.asarray(luff_rad, dtype=float)
    radius = np.array([tip_position_m(model, angle)[0] for angle in np.atleast_1d(luff).tolist()]).reshape(luff.shape)
    c, s = np.cos(slew), np.sin(slew)
    dx, dy = np.asarray(grab_x) - radius * c, np.asarray(grab_y) - radius * s
    return -s * dx + c * dy, c * dx + s * dy
