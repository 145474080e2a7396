"""The single-call exchange (exchange.c) for FMI 2.0 and FMI 3.0
co-simulation FMUs, built by gcc into the cache on first use.

Optional by design: where it cannot be built, the bridge keeps its three
ctypes calls per step (the same results, slower) — a supplier's FMU must
never need a compiler to be coupled. The library is cached as
``<cache>/bridge/exchange-<source key>-<compiler key>.so``: the source key
hashes exchange.c and the flags, the compiler key gcc's ``--version``. On a
machine without gcc the library built for this source by any compiler is
used, so a built cache needs no compiler.
"""

from __future__ import annotations

import ctypes
import struct
from collections.abc import Sequence
from functools import cache
from pathlib import Path

from grabtwin.native import cached_library

_SOURCE = Path(__file__).with_name("exchange.c")
# -ffp-contract=off: no fused multiply-add, so the scaling rounds exactly as
# the plain Python path's does (bit-identical results either way).
_FLAGS = ("-O2", "-ffp-contract=off", "-shared", "-fPIC", "-std=c99", "-Wall", "-Wextra", "-Werror")

# Codes of the exchange: 16 * stage + detail (see exchange.c).
STAGE_SET, STAGE_STEP, STAGE_GET, STAGE_NON_FINITE_OUTPUT, STAGE_NON_FINITE_INPUT, STAGE_TERMINATE = 1, 2, 3, 4, 5, 6
# io block: t, dt, the three input signals, then the outputs.
_IO_OUTPUTS = 5
OUTPUTS_OFFSET = _IO_OUTPUTS * struct.calcsize("d")  # bytes


class _Plan(ctypes.Structure):
    _fields_ = [
        ("component", ctypes.c_void_p),
        ("set_values", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("get_values", ctypes.c_void_p),
        ("n_in", ctypes.c_size_t),
        ("n_out", ctypes.c_size_t),
        ("vr_in", ctypes.POINTER(ctypes.c_uint32)),
        ("vr_out", ctypes.POINTER(ctypes.c_uint32)),
        ("in_signal", ctypes.POINTER(ctypes.c_uint32)),
        ("in_factor", ctypes.POINTER(ctypes.c_double)),
        ("in_offset", ctypes.POINTER(ctypes.c_double)),
        ("out_factor", ctypes.POINTER(ctypes.c_double)),
        ("out_offset", ctypes.POINTER(ctypes.c_double)),
        ("values_in", ctypes.POINTER(ctypes.c_double)),
        ("values_out", ctypes.POINTER(ctypes.c_double)),
        ("io", ctypes.POINTER(ctypes.c_double)),
    ]


class Exchange:
    """One FMU instance's exchange plan: everything but the step's time and
    signals, fixed once. Per step: ``write(io, 0, t, dt, position, rate,
    valve)``, then ``call(plan)`` (0 or a code of exchange.c), then
    ``read(io, OUTPUTS_OFFSET)`` gives the outputs in SI, effort first."""

    __slots__ = ("_keep", "call", "io", "plan", "read", "values_out", "write")

    def __init__(self, fn, component: int, functions: Sequence, vr_in: Sequence[int], in_signal: Sequence[int],
                 in_factor: Sequence[float], in_offset: Sequence[float], vr_out: Sequence[int],
                 out_factor: Sequence[float], out_offset: Sequence[float]):
        n_in, n_out = len(vr_in), len(vr_out)
        uint, real = ctypes.c_uint32, ctypes.c_double
        arrays = (
            (uint * n_in)(*vr_in), (uint * n_out)(*vr_out), (uint * n_in)(*in_signal),
            (real * n_in)(*in_factor), (real * n_in)(*in_offset),
            (real * n_out)(*out_factor), (real * n_out)(*out_offset),
            (real * n_in)(), (real * n_out)(), (real * (_IO_OUTPUTS + n_out))(),
        )
        self.values_out = arrays[8]
        self.io = arrays[9]
        set_values, do_step, get_values = (ctypes.cast(f, ctypes.c_void_p) for f in functions)
        plan = _Plan(component, set_values, do_step, get_values, n_in, n_out,
                     *(ctypes.cast(a, ctypes.POINTER(a._type_)) for a in arrays))
        self._keep = (plan, arrays)  # the plan points into the arrays
        self.plan = ctypes.byref(plan)
        self.call = fn
        self.write = struct.Struct("5d").pack_into
        self.read = struct.Struct(f"{n_out}d").unpack_from


Fmi2Exchange = Exchange  # the name of the FMI 2.0-only original


@cache
def _library():
    target = cached_library(_SOURCE, _FLAGS, subdir="bridge")
    if target is None:
        return None
    try:
        return ctypes.CDLL(str(target))
    except OSError:
        return None


def _function(name: str):
    lib = _library()
    if lib is None:
        return None
    fn = getattr(lib, name)
    # No argtypes: the one argument is always a byref() of a _Plan, which
    # ctypes passes as a pointer as it is; checking it against a declared
    # type would double the cost of the call (0.13 -> 0.3 us).
    fn.restype = ctypes.c_int
    return fn


@cache
def fmi2_exchange():
    """The compiled FMI 2.0 exchange function, or None if it cannot be built here."""
    return _function("grabtwin_fmi2_exchange")


@cache
def fmi3_exchange():
    """The compiled FMI 3.0 exchange function, or None if it cannot be built here."""
    return _function("grabtwin_fmi3_exchange")


def clear_cache() -> None:
    """Forget the loaded library (tests that change PATH or the cache directory)."""
    _library.cache_clear()
    fmi2_exchange.cache_clear()
    fmi3_exchange.cache_clear()
