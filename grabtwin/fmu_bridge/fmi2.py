"""The FMI 2.0 co-simulation calls of the bridge: instantiate (with the
logger callback), set parameters, initialise, and the per-step calls.

Everything here is FMI 2.0 only; grabtwin.fmu_bridge.coupling drives it and
owns what both versions share (checks, scaling, failure handling).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path

from .fastpath import STAGE_GET, STAGE_SET, STAGE_STEP

MAJOR = "2"
# What each stage of an exchange is called in messages (codes of exchange.c).
STAGE_NAMES = {STAGE_SET: "fmi2SetReal (inputs)", STAGE_STEP: "fmi2DoStep", STAGE_GET: "getting outputs"}
_OK_OR_WARNING = 1


def instantiate(instantiation_token: str, model_identifier: str, unzip_dir: Path, instance_name: str,
                log: Callable[[int, object, object], None]):
    """An instantiated fmpy FMU2Slave; `log(status, category, message)` receives
    everything the FMU logs (fmpy's proxy formats the variadic message first)."""
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (
        FMU2Slave,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    slave = FMU2Slave(guid=instantiation_token, unzipDirectory=str(unzip_dir),
                      modelIdentifier=model_identifier, instanceName=instance_name)
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, category, message: log(status, category, message))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))
    slave.instantiate(callbacks=callbacks, loggingOn=True)
    # All categories stay on: restricting them (fmi2SetDebugLogging) makes
    # some FMUs drop uncategorised messages, e.g. pythonfmu's exception
    # reports, which are exactly the ones needed. The log is bounded.
    return slave


def set_parameter(slave, type_name: str, vr: int, value: float) -> None:
    if type_name == "Real":
        slave.setReal([vr], [value])
    else:  # Integer, Enumeration
        slave.setInteger([vr], [value])


def initialise(slave, start_time_s: float) -> None:
    """setupExperiment, enter and exit initialisation mode (FMICallException on failure)."""
    slave.setupExperiment(startTime=start_time_s)
    slave.enterInitializationMode()
    slave.exitInitializationMode()


def functions(slave) -> tuple:
    """(fmi2SetReal, fmi2DoStep, fmi2GetReal) as fmpy resolved them, for the compiled plan."""
    dll = slave.dll
    return dll.fmi2SetReal, dll.fmi2DoStep, dll.fmi2GetReal


def plain_exchange(slave, vr_in, n_in: int, values_in, vr_out, n_out: int, values_out):
    """The exchange as three ctypes calls (where the compiled one is not built):
    ``exchange(t, dt)`` sets `values_in`, does the step and gets `values_out`,
    returning 0 or 16 * stage + status like exchange.c."""
    component = slave.component
    set_real, do_step, get_real = functions(slave)

    def exchange(t: float, dt: float) -> int:
        if n_in:
            st = set_real(component, vr_in, n_in, values_in)
            if st > _OK_OR_WARNING:
                return 16 * STAGE_SET + st
        st = do_step(component, t, dt, 1)
        if st > _OK_OR_WARNING:
            return 16 * STAGE_STEP + st
        st = get_real(component, vr_out, n_out, values_out)
        if st > _OK_OR_WARNING:
            return 16 * STAGE_GET + st
        return 0

    return exchange


def get_outputs(slave, vr_out, n_out: int, values_out) -> int:
    """fmi2GetReal into `values_out`; the FMI status."""
    return slave.dll.fmi2GetReal(slave.component, vr_out, n_out, values_out)
