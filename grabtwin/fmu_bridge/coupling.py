"""Run one FMI 2.0 / 3.0 co-simulation FMU as the drive of one twin actuator.

Time convention: ``step(t, dt, ...)`` / ``advance(t, dt, ...)`` hand the FMU
the actuator state and valve command the caller passes, advance it from
`t` to `t + dt` and return its effort and pressures at `t + dt`. Which state
that is, is the caller's choice: the twin (grabtwin.twin.drives) exchanges
staggered — the joint gets the FMU's effort at the start of its step, then
the FMU is advanced over that step with the joint's state at its *end*
(symplectic Euler on the oil column). `initial` holds the outputs right
after initialisation, for the very first step.

The concerns are split as FMPy splits them: archive.py checks the archive
(unzip, modelDescription, platform binary), fmi2.py and fmi3.py make the
version's calls, fastpath.py / exchange.c the single-call exchange of
either version; this module holds what both share — the life cycle, the
checks and the scaling of every exchanged value, and the failure handling.
"""

from __future__ import annotations

import ctypes
import math
import numbers
import shutil
import struct
import tempfile
import weakref
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy.fmi1 import FMICallException

from . import fmi2, fmi3
from .archive import check_binary, extract, read_model_description, resolve_fmu_path
from .binding import BoundMapping, bind_mapping, resolve_parameters
from .errors import FmuError, FmuMappingError, status_label
from .fastpath import (
    OUTPUTS_OFFSET,
    STAGE_NON_FINITE_INPUT,
    STAGE_NON_FINITE_OUTPUT,
    STAGE_TERMINATE,
    Exchange,
    fmi2_exchange,
    fmi3_exchange,
)
from .mapping import INPUT_SIGNALS, FmuMapping

_OK_OR_WARNING = 1
_DISCARD, _ERROR, _FATAL = 2, 3, 4
# A communication point off by less than this fraction of a step is rounding in
# the caller's clock; more means a step was skipped or repeated.
_TIME_TOLERANCE_STEPS = 1e-3
_VERSIONS = {"2": fmi2, "3": fmi3}


@dataclass(frozen=True, slots=True)
class CouplingOutput:
    time_s: float  # the communication point these outputs belong to
    effort: float  # N.m (rotational) or N (linear), positive accelerates the coordinate positive
    pressures: dict[str, float]  # Pa, keyed by machine-log column


class FmuCoupling:
    """One FMU instance bound to one actuator through a mapping.

    Opening it resolves the FMU (a builtin one is built through
    grabtwin.fmus.build into `cache_dir`, or found there), checks the
    mapping against the modelDescription (names, causalities, types, and
    units: the FMU's own unit definitions convert its values where they
    differ from the mapping's unit in scale only, and refuse a mapping whose
    unit has other dimensions), sets the parameters from `datasheet_values`
    (flat_values of a Datasheet) and `twin_values` (SI, the names the
    mapping's `twin` entries ask for), initialises at `start_time_s` and
    reads `initial`. `joint` ("rotational" or "linear"), when given, is the
    kind of actuator the caller couples; a mapping of the other kind is
    refused. `step_size_s` is the nominal communication step: every `dt`
    must equal it when the FMU cannot handle a variable step, and it sets
    the tolerance on the communication points. The FMU is extracted into a
    fresh directory under `work_dir` (default: the system's temporary
    directory; a relative path is taken from the current directory).

    Each exchange (set inputs, doStep, get outputs) is one foreign call with
    a plan prepared here (fastpath.py) for FMI 2.0 and 3.0 alike; without a
    compiler the three calls are made from Python, with identical results.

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
        joint: str | None = None,
    ) -> None:
        if not (math.isfinite(step_size_s) and step_size_s > 0):
            raise ValueError(f"step_size_s must be finite and positive, got {step_size_s!r}")
        if not math.isfinite(start_time_s):
            raise ValueError(f"start_time_s must be finite, got {start_time_s!r}")
        if joint is not None and joint != mapping.joint:
            raise FmuMappingError(
                f"{mapping.source}: [outputs] effort: unit {mapping.effort.unit.symbol!r} makes the FMU a "
                f"{mapping.joint} actuator, but it is coupled here on a {joint} one"
            )
        self.mapping = mapping
        self.step_size_s = float(step_size_s)
        self._closed = True  # until an instance exists, close() has nothing to do
        self._slave: Any = None
        # (FMI status, formatted message), most recent last
        self._messages: deque[tuple[int, str]] = deque(maxlen=max_log_messages)

        self.fmu_path = resolve_fmu_path(mapping, cache_dir)
        md = read_model_description(self.fmu_path)
        self.bound: BoundMapping = bind_mapping(mapping, md, str(self.fmu_path))
        parameter_values = resolve_parameters(self.bound, datasheet_values, twin_values or {})
        check_binary(self.fmu_path, self.bound.fmi_major, self.bound.model_identifier)
        self._api = _VERSIONS[self.bound.fmi_major]

        base = Path(work_dir).absolute() if work_dir is not None else None
        self._unzip_dir = Path(tempfile.mkdtemp(prefix="grabtwin-fmu-", dir=base)).absolute()
        # Removes the extracted files even if the caller forgets close().
        self._finalizer = weakref.finalize(self, shutil.rmtree, self._unzip_dir, True)
        try:
            extract(self.fmu_path, self._unzip_dir)
            b = self.bound
            self._slave = self._api.instantiate(
                b.instantiation_token, b.model_identifier, self._unzip_dir,
                instance_name or f"grabtwin_{b.model_identifier}", self._log)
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

    def _initialise(self, parameter_values, start_time_s: float) -> None:
        s = self._slave
        for bp, value in parameter_values:
            try:
                self._api.set_parameter(s, bp.type, bp.value_reference, value)
            except FMICallException as exc:
                raise self._error(
                    f"setting parameter {bp.map.variable!r} = {value!r} failed with status "
                    f"{status_label(exc.status)} ([parameters] of {self.mapping.source})"
                ) from exc
        try:
            self._api.initialise(s, start_time_s)
        except FMICallException as exc:
            raise self._error(
                f"initialisation failed: {exc.function} returned {status_label(exc.status)}") from exc

    def _prepare_step_path(self) -> None:
        """Precompute everything per step: value references, buffers, factors, the exchange."""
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
        # (index into (position, rate, valve), FMU per SI, FMU value at SI zero)
        self._in_plan = tuple((INPUT_SIGNALS.index(x.map.signal), x.in_factor, x.in_offset) for x in b.inputs)
        self._effort_factor, self._effort_offset = b.effort.out_factor, b.effort.out_offset
        self._pressure_plan = tuple(
            (x.map.signal, i + 1, x.out_factor, x.out_offset) for i, x in enumerate(b.pressures))
        self._time_tolerance_s = _TIME_TOLERANCE_STEPS * self.step_size_s
        self._checked_dt = math.nan  # never equal: the first dt is checked
        self._stage_names = self._api.STAGE_NAMES
        self._plain = self._api.plain_exchange(s, self._vr_in, n_in, self._val_in, self._vr_out, n_out,
                                               self._val_out)
        # Looked up here, by name, so that tests can take the compiled path away.
        fn = fmi2_exchange() if b.fmi_major == "2" else fmi3_exchange()
        self._fast = None
        if fn is not None:
            self._fast = Exchange(
                fn, _address(s.component), self._api.functions(s),
                vr_in=[x.value_reference for x in b.inputs], in_signal=[k for k, _, _ in self._in_plan],
                in_factor=[f for _, f, _ in self._in_plan], in_offset=[o for _, _, o in self._in_plan],
                vr_out=[x.value_reference for x in outputs],
                out_factor=[self._effort_factor] + [f for _, _, f, _ in self._pressure_plan],
                out_offset=[self._effort_offset] + [o for _, _, _, o in self._pressure_plan])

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
            raise self._error(f"terminate returned {status_label(status)}")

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
        return tuple(text for _, text in self._messages)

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
        """Advance from `t` to `t + dt` with the actuator state the caller passes (SI).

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
                self._exchange_failed(code, t, dt, (position, rate, valve))
            self._time_s = t + dt
            out = fast.read(fast.io, OUTPUTS_OFFSET)
            self.effort = out[0]
            self.pressure_values = out[1:]
            return self.effort
        signals = (position, rate, valve)
        buf = self._val_in
        i = 0
        for k, factor, offset in self._in_plan:
            v = signals[k]
            try:
                x = v * factor + offset
            except TypeError:
                x = math.nan
            if x - x != 0.0:  # NaN or infinite (or None): the FMU must never see it
                self._bad_input(k, v, t)
            buf[i] = x
            i += 1
        code = self._plain(t, dt)
        if code:
            self._exchange_failed(code, t, dt, signals)
        self._time_s = t + dt
        self._scale_outputs(t + dt)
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

    def _exchange_failed(self, code: int, t: float, dt: float, signals: tuple):
        """Raise for a code of the exchange (exchange.c's, which the plain path returns too)."""
        stage, detail = divmod(code, 16)
        if stage == STAGE_NON_FINITE_INPUT:
            self._bad_input(detail, signals[detail], t)  # nothing reached the FMU
        if stage == STAGE_NON_FINITE_OUTPUT:
            out = self._fast.values_out if self._fast is not None else self._val_out
            self._non_finite_outputs(out, t + dt)
        if stage == STAGE_TERMINATE:
            # The FMU is fine but will not go on: terminate and free it.
            self._abort(f"fmi3DoStep at t={t!r} s: the FMU requested termination", _DISCARD)
        self._fail(self._stage_names.get(stage, "the exchange"), detail, t)

    def _non_finite_outputs(self, out, t: float):
        values = {self.bound.effort.map.variable: out[0]}
        values.update({b.map.variable: out[i + 1] for i, b in enumerate(self.bound.pressures)})
        self._abort(f"non-finite output at t={t!r} s: {values}", _DISCARD)

    def _scale_outputs(self, t: float) -> None:
        """Check the FMU's outputs in `_val_out` and scale them to SI."""
        out = self._val_out
        total = 0.0
        for i in range(self._n_out):
            total += out[i]
        if total - total != 0.0:  # some output is NaN or infinite
            self._non_finite_outputs(out, t)
        self.effort = out[0] * self._effort_factor + self._effort_offset
        self.pressure_values = tuple(out[i] * f + o for _, i, f, o in self._pressure_plan)

    @property
    def pressure_columns(self) -> tuple[str, ...]:
        """Log columns of ``pressure_values``, in order."""
        return tuple(column for column, _, _, _ in self._pressure_plan)

    def pressures(self) -> dict[str, float]:
        """The pressures (Pa, keyed by log column) at the last communication point."""
        return dict(zip(self.pressure_columns, self.pressure_values))

    def _read_outputs(self, t: float) -> CouplingOutput:
        st = self._api.get_outputs(self._slave, self._vr_out, self._n_out, self._val_out)
        if st > _OK_OR_WARNING:
            self._fail("getting outputs", st, t)
        self._scale_outputs(t)
        return CouplingOutput(t, self.effort, self.pressures())

    def _fail(self, what: str, status: int, t: float):
        """An FMI call returned `status` (> Warning): free what FMI allows, raise."""
        self._abort(f"{what} returned {status_label(status)} at t={t!r} s", status)

    def _abort(self, message: str, release_status: int):
        error = self._error(message)
        self._release(status=release_status)
        raise error

    def _error(self, message: str) -> FmuError:
        return FmuError(message, fmu_path=self.fmu_path, log_messages=self.log_messages,
                        log_statuses=tuple(status for status, _ in self._messages))

    # -- logger callback (called from C, for FMI 2.0 and 3.0 alike) ------------

    def _log(self, status, category, message) -> None:
        status = int(status)
        self._messages.append((status, f"[{status_label(status)}] {_text(category)}: {_text(message)}"))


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


def _text(raw: Any) -> str:
    if raw is None:
        return ""
    if isinstance(raw, bytes):
        return raw.decode("utf-8", errors="replace")
    return str(raw)
