"""The FMI 3.0 co-simulation calls of the bridge: instantiate (with the log
callback), set parameters, initialise, and the per-step calls.

Everything here is FMI 3.0 only; grabtwin.fmu_bridge.coupling drives it and
owns what both versions share (checks, scaling, failure handling).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path

from .fastpath import STAGE_GET, STAGE_SET, STAGE_STEP, STAGE_TERMINATE

MAJOR = "3"
# What each stage of an exchange is called in messages (codes of exchange.c).
STAGE_NAMES = {STAGE_SET: "fmi3SetFloat64 (inputs)", STAGE_STEP: "fmi3DoStep", STAGE_GET: "getting outputs"}
_OK_OR_WARNING = 1


def instantiate(instantiation_token: str, model_identifier: str, unzip_dir: Path, instance_name: str,
                log: Callable[[int, object, object], None]):
    """An instantiated fmpy FMU3Slave (co-simulation, no early return, no event
    mode); `log(status, category, message)` receives everything the FMU logs."""
    from fmpy.fmi3 import FMU3Slave

    slave = FMU3Slave(guid=instantiation_token, unzipDirectory=str(unzip_dir),
                      modelIdentifier=model_identifier, instanceName=instance_name)
    slave.instantiate(loggingOn=True,
                      logMessage=lambda env, status, category, message: log(status, category, message))
    return slave


def set_parameter(slave, type_name: str, vr: int, value: float) -> None:
    setter = "setInt64" if type_name == "Enumeration" else f"set{type_name}"
    getattr(slave, setter)([vr], [value])


def initialise(slave, start_time_s: float) -> None:
    """Enter and exit initialisation mode (FMICallException on failure)."""
    slave.enterInitializationMode(startTime=start_time_s)
    slave.exitInitializationMode()


def functions(slave) -> tuple:
    """(fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64) as fmpy resolved them, for the compiled plan."""
    dll = slave.dll
    return dll.fmi3SetFloat64, dll.fmi3DoStep, dll.fmi3GetFloat64


def plain_exchange(slave, vr_in, n_in: int, values_in, vr_out, n_out: int, values_out):
    """The exchange as three ctypes calls (where the compiled one is not built):
    ``exchange(t, dt)`` sets `values_in`, does the step and gets `values_out`,
    returning 0 or 16 * stage + status like exchange.c (stage 6: the FMU asked
    to terminate; its outputs are not read)."""
    component = slave.component
    set_f64, do_step, get_f64 = functions(slave)
    event, terminate, early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
    last = ctypes.c_double()
    refs = (ctypes.byref(event), ctypes.byref(terminate), ctypes.byref(early), ctypes.byref(last))

    def exchange(t: float, dt: float) -> int:
        if n_in:
            st = set_f64(component, vr_in, n_in, values_in, n_in)
            if st > _OK_OR_WARNING:
                return 16 * STAGE_SET + st
        st = do_step(component, t, dt, True, *refs)
        if st > _OK_OR_WARNING:
            return 16 * STAGE_STEP + st
        if terminate.value:
            return 16 * STAGE_TERMINATE
        st = get_f64(component, vr_out, n_out, values_out, n_out)
        if st > _OK_OR_WARNING:
            return 16 * STAGE_GET + st
        return 0

    return exchange


def get_outputs(slave, vr_out, n_out: int, values_out) -> int:
    """fmi3GetFloat64 into `values_out`; the FMI status."""
    return slave.dll.fmi3GetFloat64(slave.component, vr_out, n_out, values_out, n_out)
