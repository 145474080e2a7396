"""Operator assistance: what the twin tells the assistance about the machine
at its present cable length and luff: the swing modes over the operating
range (grabtwin.assist.mode_survey, ``grabtwin modes``), the grab's swing
read from the pressures and joints, the soft sensor
(grabtwin.assist.estimator, ``grabtwin estimate``, and in ``grabtwin live``;
commissioned on a log of the machine by grabtwin.assist.sensor_commissioning),
and the swing damped through the slew valve (grabtwin.assist.damping, with
its baselines in grabtwin.assist.shaping and grabtwin.assist.pressure_pid,
all run in the full twin by grabtwin.assist.closed_loop, its gains tuned
there by grabtwin.assist.tune, ``grabtwin tune``).

``from grabtwin.assist import DampingController`` loads only what the
controller needs."""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"DampingController": "grabtwin.assist.damping", "SwingEstimator": "grabtwin.assist.estimator",
            "InputShaper": "grabtwin.assist.shaping", "PressurePid": "grabtwin.assist.pressure_pid",
            "tune": "grabtwin.assist.tune"}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'grabtwin.assist' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
