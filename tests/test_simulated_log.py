"""The core's rows as a simulated machine log: the swing as the live stream's
spec defines it (grabtwin.twin.simulated_log)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import sample
from grabtwin.twin.machine import Twin
from grabtwin.twin.simulated_log import swing_components


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
@pytest.mark.parametrize("slew_deg", [0.0, 130.0])
def test_swing_is_measured_from_the_vertical_through_the_sheave(backend, slew_deg):
    ds, _ = sample("sample-01-slew90-L05")
    slew, luff, theta = math.radians(slew_deg), math.radians(64.0), 0.03
    with Twin(ds, 5.0, backend=backend) as twin:
        d = twin.model.cable_length_m + twin.model.static_stretch_m() - twin.model.grab.com_m[2]
        for swing, expected in (((0.0, 0.0), (0.0, 0.0)),
                                # About the radial axis: towards increasing slew angle.
                                ((theta, 0.0), (d * math.sin(theta), 0.0)),
                                # About the tangential axis: towards the slew axis.
                                ((0.0, theta), (0.0, -d * math.sin(theta)))):
            twin.place(slew, luff, swing_rad=swing)
            x, y, _ = twin.grab_com()
            tangential, radial = swing_components(twin.model, np.array([slew]), np.array([luff]), np.array([x]),
                                                  np.array([y]))
            # Rounding of the engines' kinematics only (measured < 1e-12 m).
            assert tangential[0] == pytest.approx(expected[0], abs=1e-9)
            assert radial[0] == pytest.approx(expected[1], abs=1e-9)
