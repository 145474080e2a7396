"""Run one FMI 2.0 / 3.0 co-simulation FMU as the drive of one twin actuator.

Time convention (explicit co-simulation): `step(t, dt, ...)` hands the FMU the
actuator state and valve command at `t`, advances it to `t + dt` and returns
its effort and pressures at `t + dt`; the backend applies that effort over the
next physics step. `initial` holds the outputs right after initialisation, for
the very first step.
"""

from __future__ import annotations

import ctypes
import math
import numbers
import shutil
import struct
import tempfile
import weakref
import zipfile
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fmpy
from fmpy.fmi1 import FMICallException

from .binding import BoundMapping, bind_mapping, resolve_parameters
from .errors import FmuError
from .fastpath import (
    OUTPUTS_OFFSET,
    STAGE_GET,
    STAGE_NON_FINITE_INPUT,
    STAGE_NON_FINITE_OUTPUT,
    STAGE_SET,
    STAGE_STEP,
    Fmi2Exchange,
    fmi2_exchange,
)
from .mapping import INPUT_SIGNALS, FmuMapping

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_OK_OR_WARNING = 1
_DISCARD, _ERROR, _FATAL = 2, 3, 4
# A communication point off by less than this fraction of a step is rounding in
# the caller's clock; more means a step was skipped or repeated.
_TIME_TOLERANCE_STEPS = 1e-3


@dataclass(frozen=True, slots=True)
class CouplingOutput:
    time_s: float  # the communication point these outputs belong to
    effort: float  # N.m (rotational) or N (linear), positive accelerates the coordinate positive
    pressures: dict[str, float]  # Pa, keyed by machine-log column


class FmuCoupling:
    """One FMU instance bound to one actuator through a mapping.

    Opening it resolves the FMU (a builtin one is built through
    grabtwin.fmus.build into `cache_dir`), checks the mapping against the
    modelDescription, sets the parameters from `datasheet_values`
    (flat_values of a Datasheet) and `twin_values` (SI, the names the mapping's
    `twin` entries ask for), initialises at `start_time_s` and reads
    `initial`. `step_size_s` is the nominal communication step: every `dt`
    must equal it when the FMU cannot handle a variable step, and it sets the
    tolerance on the communication points. The FMU is extracted into a fresh
    directory under `work_dir` (default: the system's temporary directory).

    Use it as a context manager or call `close()`. After a failure nothing is
    left behind: the instance is freed as far as the FMI state machine allows
    (after an FMI Fatal status no call at all is allowed, so the instance is
    abandoned rather than freed) and the extracted directory is removed.
    """

    def __init__(
        self,
        mapping: FmuMapping,
        *,
        datasheet_values: Mapping[str, Any],
        step_size_s: float,
        twin_values: Mapping[str, float] | None = None,
        start_time_s: float = 0.0,
        cache_dir: str | Path | None = None,
        work_dir: str | Path | None = None,
        instance_name: str | None = None,
        max_log_messages: int = 200,
    ) -> None:
        if not (math.isfinite(step_size_s) and step_size_s > 0):
            raise ValueError(f"step_size_s must be finite and positive, got {step_size_s!r}")
        if not math.isfinite(start_time_s):
            raise ValueError(f"start_time_s must be finite, got {start_time_s!r}")
        self.mapping = mapping
        self.step_size_s = float(step_size_s)
        self._closed = True  # until an instance exists, close() has nothing to do
        self._slave: Any = None
        self._messages: deque[str] = deque(maxlen=max_log_messages)

        self.fmu_path = _resolve_fmu_path(mapping, cache_dir)
        md = _read_model_description(self.fmu_path, mapping)
        self.bound: BoundMapping = bind_mapping(mapping, md, str(self.fmu_path))
        parameter_values = resolve_parameters(self.bound, datasheet_values, twin_values or {})
        _check_binary(self.fmu_path, self.bound)

        self._unzip_dir = Path(tempfile.mkdtemp(prefix="grabtwin-fmu-", dir=work_dir))
        # Removes the extracted files even if the caller forgets close().
        self._finalizer = weakref.finalize(self, shutil.rmtree, self._unzip_dir, True)
        try:
            fmpy.extract(str(self.fmu_path), str(self._unzip_dir))
            self._instantiate(instance_name or f"grabtwin_{self.bound.model_identifier}")
            self._closed = False
            self._initialise(parameter_values, float(start_time_s))
            self._prepare_step_path()
            self.initial = self._read_outputs(float(start_time_s))
        except BaseException as exc:
            cause = exc if isinstance(exc, FMICallException) else exc.__cause__
            fatal = isinstance(cause, FMICallException) and cause.status == _FATAL
            self._release(status=_FATAL if fatal else _ERROR)
            if isinstance(exc, (FmuError, KeyboardInterrupt, SystemExit)):
                raise
            raise self._error(f"opening failed: {exc}") from exc
        self._time_s = float(start_time_s)

    # -- life cycle ---------------------------------------------------------

    def _instantiate(self, instance_name: str) -> None:
        b = self.bound
        common = dict(
            guid=b.instantiation_token,
            unzipDirectory=str(self._unzip_dir),
            modelIdentifier=b.model_identifier,
            instanceName=instance_name,
        )
        if b.fmi_major == "2":
            from fmpy.fmi1 import calloc, free
            from fmpy.fmi2 import (
                FMU2Slave,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )

            self._slave = FMU2Slave(**common)
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(self._log_fmi2)
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            # The logger is variadic in C; fmpy's proxy formats the message first.
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))
            self._slave.instantiate(callbacks=callbacks, loggingOn=True)
        else:
            from fmpy.fmi3 import FMU3Slave

            self._slave = FMU3Slave(**common)
            self._slave.instantiate(loggingOn=True, logMessage=self._log_fmi3)
        # All categories stay on: restricting them (fmi2SetDebugLogging) makes
        # some FMUs drop uncategorised messages, e.g. pythonfmu's exception
        # reports, which are exactly the ones needed. The log is bounded.

    def _initialise(self, parameter_values, start_time_s: float) -> None:
        s = self._slave
        for bp, value in parameter_values:
            try:
                _set_parameter(s, self.bound.fmi_major, bp.type, bp.value_reference, value)
            except FMICallException as exc:
                raise self._error(
                    f"setting parameter {bp.map.variable!r} = {value!r} failed with status "
                    f"{_label(exc.status)} ([parameters] of {self.mapping.source})"
                ) from exc
        try:
            if self.bound.fmi_major == "2":
                s.setupExperiment(startTime=start_time_s)
                s.enterInitializationMode()
            else:
                s.enterInitializationMode(startTime=start_time_s)
            s.exitInitializationMode()
        except FMICallException as exc:
            raise self._error(f"initialisation failed: {exc.function} returned {_label(exc.status)}") from exc

    def _prepare_step_path(self) -> None:
        """Precompute everything per step: value references, buffers, factors, C functions."""
        b = self.bound
        s = self._slave
        n_in = len(b.inputs)
        outputs = (b.effort,) + b.pressures
        n_out = len(outputs)
        vr_type = ctypes.c_uint32
        self._vr_in = (vr_type * n_in)(*(x.value_reference for x in b.inputs))
        self._val_in = (ctypes.c_double * n_in)()
        self._vr_out = (vr_type * n_out)(*(x.value_reference for x in outputs))
        self._val_out = (ctypes.c_double * n_out)()
        self._n_in, self._n_out = n_in, n_out
        # (index into (position, rate, valve), FMU per SI)
        self._in_plan = tuple((INPUT_SIGNALS.index(x.map.signal), x.map.fmu_per_si) for x in b.inputs)
        self._effort_factor = b.effort.map.si_per_fmu
        self._pressure_plan = tuple((x.map.signal, i + 1, x.map.si_per_fmu) for i, x in enumerate(b.pressures))
        self._component = s.component
        self._fmi2 = b.fmi_major == "2"
        self._time_tolerance_s = _TIME_TOLERANCE_STEPS * self.step_size_s
        self._checked_dt = math.nan  # never equal: the first dt is checked
        self._fast = None
        if b.fmi_major == "2":
            self._c_set = s.dll.fmi2SetReal
            self._c_get = s.dll.fmi2GetReal
            self._c_step = s.dll.fmi2DoStep
            fast = fmi2_exchange()
            if fast is not None:
                self._fast = Fmi2Exchange(
                    fast, _address(self._component), (self._c_set, self._c_step, self._c_get),
                    vr_in=[x.value_reference for x in b.inputs], in_signal=[k for k, _ in self._in_plan],
                    in_factor=[f for _, f in self._in_plan], vr_out=[x.value_reference for x in outputs],
                    out_factor=[self._effort_factor] + [f for _, _, f in self._pressure_plan])
        else:
            self._c_set = s.dll.fmi3SetFloat64
            self._c_get = s.dll.fmi3GetFloat64
            self._c_step = s.dll.fmi3DoStep
            self._ev = ctypes.c_bool()
            self._term = ctypes.c_bool()
            self._early = ctypes.c_bool()
            self._last = ctypes.c_double()
            self._step3_refs = (
                ctypes.byref(self._ev),
                ctypes.byref(self._term),
                ctypes.byref(self._early),
                ctypes.byref(self._last),
            )

    def close(self) -> None:
        """Terminate and free the instance, remove the extracted files. Idempotent."""
        if self._closed:
            self._finalizer()
            return
        status = 0
        try:
            status = self._slave.terminate() or 0
        except FMICallException as exc:
            status = exc.status
        self._release(status=_FATAL if status == _FATAL else 0, terminated=True)
        if status > _OK_OR_WARNING:
            raise self._error(f"terminate returned {_label(status)}")

    def __enter__(self) -> FmuCoupling:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            try:
                self.close()
            except FmuError:
                pass  # the exception already in flight says more

    def _release(self, *, status: int, terminated: bool = False) -> None:
        """Free the instance as far as the FMI state machine allows after `status`."""
        s = self._slave
        self._slave = None
        self._closed = True
        if s is not None:
            try:
                if status == _FATAL:
                    # After Fatal no FMI function may be called any more; the
                    # library stays loaded, only the files go.
                    pass
                elif getattr(s, "component", None) is None:
                    s.freeLibrary()
                else:
                    if status == _DISCARD and not terminated:
                        try:
                            s.terminate()
                        except FMICallException:
                            pass
                    s.freeInstance()
            except Exception:  # noqa: BLE001 - cleanup must not mask the first error
                pass
        self._finalizer()

    # -- stepping -----------------------------------------------------------

    @property
    def time_s(self) -> float:
        """The next communication point the coupling expects."""
        return self._time_s

    @property
    def log_messages(self) -> tuple[str, ...]:
        """What the FMU has logged so far (bounded, most recent last)."""
        return tuple(self._messages)

    @property
    def closed(self) -> bool:
        return self._closed

    def step(
        self,
        t: float,
        dt: float,
        *,
        position: float | None = None,
        rate: float | None = None,
        valve: float | None = None,
    ) -> CouplingOutput:
        """Advance from `t` to `t + dt` with the actuator state at `t` (SI).

        Signals the mapping does not use are ignored, so a backend can always
        pass all three; a mapped one left out is a ValueError.
        """
        self.advance(t, dt, position=position, rate=rate, valve=valve)
        return CouplingOutput(self._time_s, self.effort, self.pressures())

    def advance(
        self,
        t: float,
        dt: float,
        *,
        position: float | None = None,
        rate: float | None = None,
        valve: float | None = None,
    ) -> float:
        """``step`` for a simulation's per-step path: the same checks and FMI
        calls, but it returns only the effort at `t + dt` (SI) and builds no
        objects; ``pressures()`` reads the pressures when they are wanted."""
        if self._closed:
            raise RuntimeError(f"{self.fmu_path}: coupling is closed")
        if abs(t - self._time_s) > self._time_tolerance_s:
            raise ValueError(f"{self.fmu_path}: step at t={t!r} s but the FMU is at {self._time_s!r} s")
        if dt != self._checked_dt:
            self._check_dt(dt)
        fast = self._fast
        if fast is not None:
            try:
                fast.write(fast.io, 0, t, dt, position, rate, valve)
            except struct.error:  # None or not a number: NaN, which a mapped input refuses
                fast.write(fast.io, 0, t, dt, *(_number_or_nan(v) for v in (position, rate, valve)))
            code = fast.call(fast.plan)
            if code:
                self._exchange_failed(code, t, (position, rate, valve))
            self._time_s = t + dt
            out = fast.read(fast.io, OUTPUTS_OFFSET)
            self.effort = out[0]
            self.pressure_values = out[1:]
            return self.effort
        signals = (position, rate, valve)
        buf = self._val_in
        i = 0
        for k, factor in self._in_plan:
            v = signals[k]
            try:
                x = v * factor
            except TypeError:
                x = math.nan
            if x - x != 0.0:  # NaN or infinite (or None): the FMU must never see it
                self._bad_input(k, v, t)
            buf[i] = x
            i += 1
        comp = self._component
        if self._fmi2:
            if i:
                st = self._c_set(comp, self._vr_in, i, buf)
                if st > _OK_OR_WARNING:
                    self._fail("fmi2SetReal (inputs)", st, t)
            st = self._c_step(comp, t, dt, 1)
            if st > _OK_OR_WARNING:
                self._fail("fmi2DoStep", st, t)
        else:
            if i:
                st = self._c_set(comp, self._vr_in, i, buf, i)
                if st > _OK_OR_WARNING:
                    self._fail("fmi3SetFloat64 (inputs)", st, t)
            st = self._c_step(comp, t, dt, True, *self._step3_refs)
            if st > _OK_OR_WARNING:
                self._fail("fmi3DoStep", st, t)
            if self._term.value:
                # The FMU is fine but will not go on: terminate and free it.
                self._abort(f"fmi3DoStep at t={t!r} s: the FMU requested termination", _DISCARD)
        self._time_s = t + dt
        self._read_raw(t + dt)
        return self.effort

    def _check_dt(self, dt: float) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"{self.fmu_path}: dt must be finite and positive, got {dt!r}")
        if not self.bound.variable_step and abs(dt - self.step_size_s) > 1e-9 * self.step_size_s:
            raise ValueError(
                f"{self.fmu_path}: FMU cannot handle a variable step; dt={dt!r} s, step size {self.step_size_s!r} s"
            )
        self._checked_dt = dt

    def _bad_input(self, k: int, v, t: float):
        raise ValueError(
            f"{self.fmu_path}: input {INPUT_SIGNALS[k]!r} (mapped in {self.mapping.source}) "
            f"is {v!r} at t={t!r} s; it must be a finite number"
        )

    def _exchange_failed(self, code: int, t: float, signals: tuple):
        stage, detail = divmod(code, 16)
        if stage == STAGE_NON_FINITE_INPUT:
            self._bad_input(detail, signals[detail], t)  # nothing reached the FMU
        if stage == STAGE_NON_FINITE_OUTPUT:
            self._non_finite_outputs(self._fast.values_out, t + self.step_size_s)
        what = {STAGE_SET: "fmi2SetReal (inputs)", STAGE_STEP: "fmi2DoStep", STAGE_GET: "getting outputs"}
        self._fail(what.get(stage, "the exchange"), detail, t)

    def _non_finite_outputs(self, out, t: float):
        values = {self.bound.effort.map.variable: out[0]}
        values.update({b.map.variable: out[i + 1] for i, b in enumerate(self.bound.pressures)})
        self._abort(f"non-finite output at t={t!r} s: {values}", _DISCARD)

    def _read_raw(self, t: float) -> None:
        out = self._val_out
        if self._fmi2:
            st = self._c_get(self._component, self._vr_out, self._n_out, out)
        else:
            st = self._c_get(self._component, self._vr_out, self._n_out, out, self._n_out)
        if st > _OK_OR_WARNING:
            self._fail("getting outputs", st, t)
        total = 0.0
        for i in range(self._n_out):
            total += out[i]
        if total - total != 0.0:  # some output is NaN or infinite
            self._non_finite_outputs(out, t)
        self.effort = out[0] * self._effort_factor
        self.pressure_values = tuple(out[i] * f for _, i, f in self._pressure_plan)

    @property
    def pressure_columns(self) -> tuple[str, ...]:
        """Log columns of ``pressure_values``, in order."""
        return tuple(column for column, _, _ in self._pressure_plan)

    def pressures(self) -> dict[str, float]:
        """The pressures (Pa, keyed by log column) at the last communication point."""
        return dict(zip(self.pressure_columns, self.pressure_values))

    def _read_outputs(self, t: float) -> CouplingOutput:
        self._read_raw(t)
        return CouplingOutput(t, self.effort, self.pressures())

    def _fail(self, what: str, status: int, t: float):
        """An FMI call returned `status` (> Warning): free what FMI allows, raise."""
        self._abort(f"{what} returned {_label(status)} at t={t!r} s", status)

    def _abort(self, message: str, release_status: int):
        error = self._error(message)
        self._release(status=release_status)
        raise error

    def _error(self, message: str) -> FmuError:
        return FmuError(message, fmu_path=self.fmu_path, log_messages=tuple(self._messages))

    # -- logger callbacks (called from C) -------------------------------------

    def _log_fmi2(self, env, instance_name, status, category, message) -> None:
        self._messages.append(f"[{_label(status)}] {_text(category)}: {_text(message)}")

    def _log_fmi3(self, env, status, category, message) -> None:
        self._messages.append(f"[{_label(status)}] {_text(category)}: {_text(message)}")


def _number_or_nan(v) -> float:
    return float(v) if isinstance(v, numbers.Real) else math.nan


def _address(handle) -> int:
    """An FMI instance handle (a ctypes pointer or an int) as an address."""
    if isinstance(handle, int):
        return handle
    value = ctypes.cast(handle, ctypes.c_void_p).value
    if value is None:
        raise ValueError("the FMU returned a null instance")
    return value


def _label(status: int) -> str:
    return _STATUS[status] if 0 <= status < len(_STATUS) else f"illegal status {status}"


def _text(raw: Any) -> str:
    if raw is None:
        return ""
    if isinstance(raw, bytes):
        return raw.decode("utf-8", errors="replace")
    return str(raw)


def _resolve_fmu_path(mapping: FmuMapping, cache_dir: str | Path | None) -> Path:
    if mapping.fmu_path is not None:
        if not mapping.fmu_path.is_file():
            raise FmuError(
                f"no such FMU file (named by [fmu] path in {mapping.source})", fmu_path=mapping.fmu_path
            )
        return mapping.fmu_path
    try:
        from grabtwin.fmus.build import build_fmu
    except ImportError as exc:
        raise FmuError(
            f"builtin FMU {mapping.builtin!r} (named in {mapping.source}) needs grabtwin.fmus.build: {exc}",
            fmu_path=mapping.source,
        ) from exc
    return Path(build_fmu(mapping.builtin, cache_dir=cache_dir))


def _read_model_description(path: Path, mapping: FmuMapping):
    try:
        is_zip = zipfile.is_zipfile(path)
        names = zipfile.ZipFile(path).namelist() if is_zip else []
    except (OSError, zipfile.BadZipFile) as exc:
        raise FmuError(f"cannot open FMU archive: {exc}", fmu_path=path) from exc
    if not is_zip:
        raise FmuError("not an FMU: the file is not a zip archive", fmu_path=path)
    if "modelDescription.xml" not in names:
        raise FmuError("not an FMU: the archive has no modelDescription.xml", fmu_path=path)
    try:
        md = fmpy.read_model_description(str(path), validate=True)
    except Exception as exc:
        raise FmuError(f"invalid modelDescription.xml: {exc}", fmu_path=path) from exc
    major = str(md.fmiVersion).split(".")[0]
    if major not in ("2", "3"):
        raise FmuError(f"FMI version {md.fmiVersion} is not supported (2.0 or 3.0 only)", fmu_path=path)
    if md.coSimulation is None:
        kinds = [k for k, v in (("model exchange", md.modelExchange),
                                ("scheduled execution", getattr(md, "scheduledExecution", None))) if v]
        raise FmuError(
            f"the FMU offers no co-simulation interface (only {', '.join(kinds) or 'nothing'}); "
            "the bridge couples co-simulation FMUs only",
            fmu_path=path,
        )
    return md


def _check_binary(path: Path, bound: BoundMapping) -> None:
    platform = fmpy.platform if bound.fmi_major == "2" else fmpy.platform_tuple
    binary = f"binaries/{platform}/{bound.model_identifier}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if binary not in names:
        found = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuError(
            f"no binary for this platform ({binary}); the FMU has: {', '.join(found) or 'no binaries'}",
            fmu_path=path,
        )


def _set_parameter(slave, major: str, type_name: str, vr: int, value: float) -> None:
    if major == "2":
        if type_name == "Real":
            slave.setReal([vr], [value])
        else:  # Integer, Enumeration
            slave.setInteger([vr], [value])
        return
    setter = "setInt64" if type_name == "Enumeration" else f"set{type_name}"
    getattr(slave, setter)([vr], [value])
