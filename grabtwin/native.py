"""Small C helpers compiled on first use into the cache: the FMU bridge's
single-call exchange (grabtwin/fmu_bridge/exchange.c) and the core's loop
(grabtwin/twin/kernel.c).

A helper is built by gcc into ``<cache>/<subdir>/<stem>-<source key>-<compiler
key>.so``: the source key hashes the C source and the flags, the compiler key
the compiler's identity. Without a working gcc the newest build of the same
source by any compiler is used, so a cache built once needs no compiler
(grabtwin.fmus.build keys the FMUs the same way). Where neither exists the
helper is simply absent and its caller keeps its pure-Python path, with
identical results.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path


def _compiler_version(gcc: str | None) -> str | None:
    if gcc is None:
        return None
    try:
        return subprocess.run([gcc, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None


def cached_library(source: Path, flags: tuple[str, ...], libs: tuple[str, ...] = (), *, subdir: str) -> Path | None:
    """The shared library built from ``source``: from the cache, built now, or
    None where it can be neither."""
    from grabtwin.fmus.build import default_cache_dir, find_cached

    directory = (default_cache_dir() / subdir).absolute()
    source_key = hashlib.sha256(source.read_bytes() + " ".join(flags + libs).encode()).hexdigest()[:16]
    gcc = shutil.which("gcc")
    version = _compiler_version(gcc)
    if version is None:
        return find_cached(directory, f"{source.stem}-{source_key}-", ".so")
    target = directory / f"{source.stem}-{source_key}-{hashlib.sha256(version.encode()).hexdigest()[:12]}.so"
    if target.exists():
        return target
    directory.mkdir(parents=True, exist_ok=True)
    # Built beside the target and renamed: an interrupted build never leaves
    # a half-written library under the final name.
    fd, tmp = tempfile.mkstemp(prefix=f".{source.stem}-", suffix=".so", dir=directory)
    os.close(fd)
    try:
        result = subprocess.run([gcc, *flags, str(source), "-o", tmp, *libs], capture_output=True, check=False)
        if result.returncode != 0:
            return None
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target
