"""The single-call FMI 2.0 exchange (exchange.c), built by gcc into the
cache on first use, keyed by its source, the compiler and the flags.

Optional by design: where no compiler is found or the build fails, the
bridge keeps its three ctypes calls per step (the same results, slower) —
a supplier's FMU must never need a compiler to be coupled.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import struct
import subprocess
import tempfile
from collections.abc import Sequence
from functools import cache
from pathlib import Path

_SOURCE = Path(__file__).with_name("exchange.c")
_FLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-Wall", "-Wextra", "-Werror")

# Codes of grabtwin_fmi2_exchange: 16 * stage + detail (see exchange.c).
STAGE_SET, STAGE_STEP, STAGE_GET, STAGE_NON_FINITE_OUTPUT, STAGE_NON_FINITE_INPUT = 1, 2, 3, 4, 5
# io block: t, dt, the three input signals, then the outputs.
_IO_OUTPUTS = 5
OUTPUTS_OFFSET = _IO_OUTPUTS * struct.calcsize("d")  # bytes


class _Plan(ctypes.Structure):
    _fields_ = [
        ("component", ctypes.c_void_p),
        ("set_real", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("get_real", ctypes.c_void_p),
        ("n_in", ctypes.c_size_t),
        ("n_out", ctypes.c_size_t),
        ("vr_in", ctypes.POINTER(ctypes.c_uint)),
        ("vr_out", ctypes.POINTER(ctypes.c_uint)),
        ("in_signal", ctypes.POINTER(ctypes.c_uint)),
        ("in_factor", ctypes.POINTER(ctypes.c_double)),
        ("out_factor", ctypes.POINTER(ctypes.c_double)),
        ("values_in", ctypes.POINTER(ctypes.c_double)),
        ("values_out", ctypes.POINTER(ctypes.c_double)),
        ("io", ctypes.POINTER(ctypes.c_double)),
    ]


class Fmi2Exchange:
    """One FMU instance's exchange plan: everything but the step's time and
    signals, fixed once. Per step: ``write(io, 0, t, dt, position, rate,
    valve)``, then ``call(plan)`` (0 or a code of exchange.c), then
    ``read(io, OUTPUTS_OFFSET)`` gives the outputs in SI, effort first."""

    __slots__ = ("_keep", "call", "io", "plan", "read", "values_out", "write")

    def __init__(self, fn, component: int, functions: Sequence, vr_in: Sequence[int], in_signal: Sequence[int],
                 in_factor: Sequence[float], vr_out: Sequence[int], out_factor: Sequence[float]):
        n_in, n_out = len(vr_in), len(vr_out)
        uint, real = ctypes.c_uint, ctypes.c_double
        arrays = (
            (uint * n_in)(*vr_in), (uint * n_out)(*vr_out), (uint * n_in)(*in_signal),
            (real * n_in)(*in_factor), (real * n_out)(*out_factor), (real * n_in)(), (real * n_out)(),
            (real * (_IO_OUTPUTS + n_out))(),
        )
        self.values_out = arrays[6]
        self.io = arrays[7]
        set_real, do_step, get_real = (ctypes.cast(f, ctypes.c_void_p) for f in functions)
        plan = _Plan(component, set_real, do_step, get_real, n_in, n_out,
                     *(ctypes.cast(a, ctypes.POINTER(a._type_)) for a in arrays))
        self._keep = (plan, arrays)  # the plan points into the arrays
        self.plan = ctypes.byref(plan)
        self.call = fn
        self.write = struct.Struct("5d").pack_into
        self.read = struct.Struct(f"{n_out}d").unpack_from


def _cache_dir() -> Path:
    from grabtwin.fmus.build import default_cache_dir

    return default_cache_dir() / "bridge"


@cache
def fmi2_exchange():
    """The compiled exchange function, or None if it cannot be built here."""
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    try:
        version = subprocess.run([gcc, "--version"], capture_output=True, text=True, check=True).stdout
        key = hashlib.sha256(_SOURCE.read_bytes() + version.encode() + " ".join(_FLAGS).encode()).hexdigest()[:20]
        target = _cache_dir() / f"exchange-{key}.so"
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            # Build beside the target and rename: an interrupted build never
            # leaves a half-written library under the final name.
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
            os.close(fd)
            try:
                subprocess.run([gcc, *_FLAGS, str(_SOURCE), "-o", tmp], capture_output=True, check=True)
                os.replace(tmp, target)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        fn = ctypes.CDLL(str(target)).grabtwin_fmi2_exchange
    except (OSError, subprocess.CalledProcessError):
        return None
    # No argtypes: the one argument is always a byref() of a _Plan, which
    # ctypes passes as a pointer as it is; checking it against a declared
    # type would double the cost of the call (0.13 -> 0.3 us).
    fn.restype = ctypes.c_int
    return fn
