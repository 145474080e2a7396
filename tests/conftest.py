"""Shared fixtures: the bundled samples and their replays, computed once per
test session (a replay takes about a second per backend).

The suite builds its FMUs, the C stepping loop and the bridge's exchange
function into a cache of its own, a fresh temporary directory set as
``$GRABTWIN_CACHE_DIR`` before any test module is imported (pytest_configure
runs before collection; grabtwin.fmus.build.default_cache_dir reads the
variable at each call, nothing reads it at import). Subprocesses the tests
start (``grabtwin calibrate`` killed and resumed, the calibration's workers)
inherit it through os.environ. Nothing is written to ~/.cache.
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
SAMPLES = ("sample-01-slew90-L05", "sample-02-slew90-L12", "sample-03-luff-slew-L08")
FIXTURES = Path(__file__).resolve().parent / "fixtures"
# A supplier's slew drive in Python: the one examples/ couples is the tests' too.
SUPPLIER_SLEW_SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "supplier_slew_drive.py"


def ready_line(proc, timeout_s: float = 120.0) -> str:
    """The first line a child prints on stdout (its "ready" contract), or,
    when none comes within timeout_s, the child killed and an AssertionError
    with what it wrote on stderr: a child stuck before it is ready must fail
    its test, not hold the suite."""
    import threading

    line: list[str] = []
    reader = threading.Thread(target=lambda: line.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout_s)
    if reader.is_alive():
        proc.kill()
        proc.wait()
        err = proc.stderr.read() if proc.stderr is not None else ""
        command = " ".join(map(str, proc.args))[:160]
        raise AssertionError(f"{command} printed no ready line within {timeout_s:.0f} s; stderr: {err!r}")
    return line[0]


def package_fmu(tool: str, script: Path, dest: Path) -> Path:
    """A slave script packaged as an FMU by pythonfmu / pythonfmu3, in a
    subprocess so the builder's sys.path and imports stay out of this process."""
    import subprocess
    import sys

    work = dest / "src"
    work.mkdir(parents=True, exist_ok=True)
    shutil.copy(script, work / script.name)
    subprocess.run([sys.executable, "-m", tool, "build", "-f", str(work / script.name), "-d", str(dest)],
                   check=True, capture_output=True, text=True, timeout=120)
    fmus = sorted(dest.glob("*.fmu"))
    assert len(fmus) == 1, fmus
    return fmus[0]

_CACHE_ENV = "GRABTWIN_CACHE_DIR"
_saved_cache_env: list[str | None] = []


def pytest_configure(config):
    _saved_cache_env.append(os.environ.get(_CACHE_ENV))
    config._grabtwin_cache_dir = tempfile.mkdtemp(prefix="grabtwin-test-cache-")
    os.environ[_CACHE_ENV] = config._grabtwin_cache_dir


def pytest_unconfigure(config):
    cache = getattr(config, "_grabtwin_cache_dir", None)
    if cache is None:
        return
    previous = _saved_cache_env.pop() if _saved_cache_env else None
    if previous is None:
        os.environ.pop(_CACHE_ENV, None)
    else:
        os.environ[_CACHE_ENV] = previous
    shutil.rmtree(cache, ignore_errors=True)


@functools.cache
def sample(name: str):
    return load_datasheet(SAMPLE_DIR / f"{name}.toml"), read_log(SAMPLE_DIR / f"{name}.csv")


@functools.cache
def replayed(name: str, backend: str):
    from grabtwin.twin.replay import ReplayOptions, replay

    ds, log = sample(name)
    return replay(ds, log, ReplayOptions(backend=backend))


def motion_stop_time(log) -> float:
    """When the operator's motion ended: the last sample where the logged
    slew or luff rate exceeds 5 mrad/s (encoder noise on the rates is
    ~0.3 mrad/s; the slews run at ~80 mrad/s)."""
    moving = (np.abs(log.rate("slew_angle")) > 5e-3) | (np.abs(log.rate("luff_angle")) > 5e-3)
    return float(log.time[np.nonzero(moving)[0][-1]])


@pytest.fixture
def sample_dir() -> Path:
    return SAMPLE_DIR
