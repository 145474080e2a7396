"""grabtwin: digital twin of a diaphragm-wall hydraulic grab.

The Python API; the ``grabtwin`` command line is a thin layer over it.

    import grabtwin

    ds = grabtwin.load_datasheet("machine.toml")
    log = grabtwin.read_log("recording.csv")
    result = grabtwin.replay(ds, log, grabtwin.ReplayOptions(backend="mujoco"))
    grabtwin.write_log("simulated.csv", result.columns)

    cal = grabtwin.calibrate("machine.toml", ["recording.csv"], "out/calibration")  # the package, callable
    print(cal.fid_initial, "->", cal.fid, cal.datasheet_path)

    cmp = grabtwin.compare("machine.toml", "recording.csv", "out/compare")
    report = grabtwin.validate("out/validation")

Every name is imported on first use (``import grabtwin`` itself loads no
engine, no numpy): see ``__all__`` and the module each name comes from in
``_EXPORTS``.
"""

from __future__ import annotations

import importlib
import types
from typing import TYPE_CHECKING, Any

# name -> module that defines it
_EXPORTS: dict[str, str] = {
    # inputs and outputs (docs/spec/)
    "Datasheet": "grabtwin.io.datasheet",
    "DatasheetError": "grabtwin.io.datasheet",
    "load_datasheet": "grabtwin.io.datasheet",
    "save_datasheet": "grabtwin.io.datasheet",
    "with_values": "grabtwin.io.datasheet",
    "MachineLog": "grabtwin.io.machine_log",
    "LogError": "grabtwin.io.machine_log",
    "read_log": "grabtwin.io.machine_log",
    "write_log": "grabtwin.io.machine_log",
    # the model and its URDF
    "MechanicalModel": "grabtwin.model.parameters",
    "ModelOptions": "grabtwin.model.parameters",
    "mechanical_model": "grabtwin.model.parameters",
    "write_urdf": "grabtwin.model.urdf",
    # the twin, its stepping core, the replay of a log
    "Twin": "grabtwin.twin.machine",
    "SteppingCore": "grabtwin.twin.core",
    "FmuMappings": "grabtwin.twin.drives",
    "ReplayOptions": "grabtwin.twin.replay",
    "ReplayResult": "grabtwin.twin.replay",
    "replay": "grabtwin.twin.replay",
    "SimulationDiverged": "grabtwin.backends.base",
    # swing modes of the twin by linearisation
    "ModeValues": "grabtwin.twin.swing_modes",
    "SwingFrequencyMap": "grabtwin.twin.swing_modes",
    "linear_swing_modes": "grabtwin.twin.swing_modes",
    # the assistance: the swing read from the pressures
    "SwingEstimator": "grabtwin.assist.estimator",
    "EstimatorSettings": "grabtwin.assist.estimator",
    "estimate_log": "grabtwin.assist.estimate",
    "swing_errors": "grabtwin.assist.estimate",
    "commission_sensor": "grabtwin.assist.sensor_commissioning",
    "SensorCommissioning": "grabtwin.assist.sensor_commissioning",
    # the assistance: the swing damped through the slew valve, and its baselines
    "DampingController": "grabtwin.assist.damping",
    "DampingGains": "grabtwin.assist.damping",
    "DampingSettings": "grabtwin.assist.damping",
    "InputShaper": "grabtwin.assist.shaping",
    "SlewManoeuvre": "grabtwin.assist.closed_loop",
    "run_closed_loop": "grabtwin.assist.closed_loop",
    "slew_figures": "grabtwin.assist.closed_loop",
    # calibration
    "CalibrationResult": "grabtwin.calibrate.api",
    "CalibrationPlan": "grabtwin.calibrate.api",
    "CalibrateInputError": "grabtwin.calibrate.api",
    "CalibrationInterrupted": "grabtwin.calibrate.api",
    "CalibrationError": "grabtwin.calibrate.calibration",
    # validation
    "compare": "grabtwin.validation.api",
    "CompareResult": "grabtwin.validation.api",
    "validate": "grabtwin.validation.api",
    "ValidationResult": "grabtwin.validation.api",
    # live on the machine
    "LiveOptions": "grabtwin.live.runtime",
    "LiveSummary": "grabtwin.live.runtime",
    "run_live": "grabtwin.live.runtime",
    "stream_log": "grabtwin.live.stream",
    # FMUs
    "FmuError": "grabtwin.fmu_bridge",
}

__all__ = sorted([*_EXPORTS, "calibrate"])


class _CallablePackage(types.ModuleType):
    """``grabtwin.calibrate`` is the calibration package (grabtwin/calibrate/,
    imported as ever: ``grabtwin.calibrate.objective`` ...) and, called, the
    API function ``grabtwin.calibrate.api.calibrate``: the function and the
    package share the name, and a module may be given a ModuleType subclass
    to add behaviour (the data model's "customizing module attribute access")."""

    def __call__(self, *args: Any, **kwargs: Any):
        from grabtwin.calibrate.api import calibrate

        return calibrate(*args, **kwargs)

    @property
    def __signature__(self):  # inspect.signature / help() show the function's
        import inspect

        from grabtwin.calibrate.api import calibrate

        return inspect.signature(calibrate)


def _make_callable(package: types.ModuleType) -> None:
    if not isinstance(package, _CallablePackage):
        package.__class__ = _CallablePackage


# The package's __init__ is a docstring: importing it here costs nothing.
from grabtwin import calibrate  # noqa: E402  (the package; callable after the next line)

_make_callable(calibrate)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'grabtwin' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next access is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and IDEs; never executed
    from grabtwin.assist.closed_loop import SlewManoeuvre, run_closed_loop, slew_figures
    from grabtwin.assist.damping import DampingController, DampingGains, DampingSettings
    from grabtwin.assist.estimate import estimate_log, swing_errors
    from grabtwin.assist.estimator import EstimatorSettings, SwingEstimator
    from grabtwin.assist.sensor_commissioning import SensorCommissioning, commission_sensor
    from grabtwin.assist.shaping import InputShaper
    from grabtwin.backends.base import SimulationDiverged
    from grabtwin.calibrate.api import (
        CalibrateInputError,
        CalibrationInterrupted,
        CalibrationPlan,
        CalibrationResult,
    )
    from grabtwin.calibrate.calibration import CalibrationError
    from grabtwin.fmu_bridge import FmuError
    from grabtwin.io.datasheet import Datasheet, DatasheetError, load_datasheet, save_datasheet, with_values
    from grabtwin.io.machine_log import LogError, MachineLog, read_log, write_log
    from grabtwin.live.runtime import LiveOptions, LiveSummary, run_live
    from grabtwin.live.stream import stream_log
    from grabtwin.model.parameters import MechanicalModel, ModelOptions, mechanical_model
    from grabtwin.model.urdf import write_urdf
    from grabtwin.twin.core import SteppingCore
    from grabtwin.twin.drives import FmuMappings
    from grabtwin.twin.machine import Twin
    from grabtwin.twin.replay import ReplayOptions, ReplayResult, replay
    from grabtwin.twin.swing_modes import ModeValues, SwingFrequencyMap, linear_swing_modes
    from grabtwin.validation.api import CompareResult, ValidationResult, compare, validate
