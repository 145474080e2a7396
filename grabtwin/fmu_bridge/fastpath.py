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
import subprocess
import tempfile
from functools import cache
from pathlib import Path

_SOURCE = Path(__file__).with_name("exchange.c")
_FLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-Wall", "-Wextra", "-Werror")


def _cache_dir() -> Path:
    from grabtwin.fmus.build import default_cache_dir

    return default_cache_dir() / "bridge"


@cache
def fmi2_exchange():
    """The exchange function with its argument types, or None if it cannot be built here."""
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
    vr = ctypes.POINTER(ctypes.c_uint32)
    real = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_void_p] * 4 + [vr, ctypes.c_size_t, real, vr, ctypes.c_size_t, real,
                                          ctypes.c_double, ctypes.c_double]
    fn.restype = ctypes.c_int
    return fn
