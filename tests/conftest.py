"""Shared fixtures: the bundled samples and their replays, computed once per
test session (a replay takes about a second per backend)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
SAMPLES = ("sample-01-slew90-L05", "sample-02-slew90-L12", "sample-03-luff-slew-L08")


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
