"""FMU parameter sets and mast-cylinder geometry from the sample datasheet."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import grabtwin.fmus
from grabtwin.fmus.parameters import (
    cylinder_length_m,
    lever_arm_m,
    luff_parameters,
    slew_parameters,
    stroke_m,
    stroke_max_m,
)
from grabtwin.io.datasheet import load_datasheet

PACKAGE_DIR = Path(grabtwin.fmus.__file__).resolve().parent
SAMPLE_DATASHEET = PACKAGE_DIR.parent / "data" / "sample" / "sample-01-slew90-L05.toml"


@pytest.fixture(scope="module")
def ds():
    return load_datasheet(SAMPLE_DATASHEET)


def fmu_parameters(name: str) -> dict[str, str]:
    """Parameter name -> type ("Real"/"Integer") declared by the FMU's XML."""
    root = ET.parse(PACKAGE_DIR / name / "modelDescription.xml").getroot()
    out = {}
    for sv in root.iter("ScalarVariable"):
        if sv.get("causality") == "parameter":
            out[sv.get("name")] = sv[0].tag
    return out


def test_slew_parameters_are_the_datasheet_keys_verbatim(ds):
    params = slew_parameters(ds, p_a_start=1.0e6, p_b_start=2.0e6)
    expected = dataclasses.asdict(ds.slew_drive) | {"p_a_start": 1.0e6, "p_b_start": 2.0e6}
    assert params == expected
    assert type(params["motors"]) is int


def test_luff_parameters_hold_the_fmu_keys(ds):
    params = luff_parameters(ds, stroke_max_m=0.5, p_piston_start=1.0e7, p_rod_start=3.0e6)
    geometry = {"base_x_m", "base_z_m", "boom_attach_m"}  # resolved by the twin, not by the FMU
    expected = {k: v for k, v in dataclasses.asdict(ds.luff_drive).items() if k not in geometry}
    expected |= {"stroke_max_m": 0.5, "p_piston_start": 1.0e7, "p_rod_start": 3.0e6}
    assert params == expected
    assert type(params["cylinders"]) is int


@pytest.mark.parametrize("name", ["slew_drive", "luff_drive"])
def test_parameter_sets_match_the_model_descriptions(ds, name):
    """Every FMU parameter is supplied, nothing else, with the XML's type."""
    if name == "slew_drive":
        params = slew_parameters(ds, p_a_start=1.0e6, p_b_start=1.0e6)
    else:
        params = luff_parameters(ds, stroke_max_m=0.5, p_piston_start=1.0e6, p_rod_start=1.0e6)
    declared = fmu_parameters(name)
    assert set(params) == set(declared)
    for key, value in params.items():
        assert isinstance(value, int if declared[key] == "Integer" else float), key


def test_non_finite_start_pressure_is_rejected(ds):
    with pytest.raises(ValueError, match="p_b_start"):
        slew_parameters(ds, p_a_start=1.0e6, p_b_start=math.nan)
    with pytest.raises(ValueError, match="stroke_max_m"):
        luff_parameters(ds, stroke_max_m=math.inf, p_piston_start=1.0e6, p_rod_start=1.0e6)


def test_cylinder_length_by_hand(ds):
    # sample: rod pin 4.84 m along the boom, base pin (0.81, -1.39); at 90 deg
    # the rod pin is at (0, 4.84): length = hypot(0.81, 6.23)
    assert cylinder_length_m(ds, math.pi / 2) == pytest.approx(math.hypot(0.81, 4.84 + 1.39), rel=1e-14)


def test_stroke_zero_at_luff_min_and_max_at_luff_max(ds):
    lo, hi = math.radians(ds.boom.luff_min_deg), math.radians(ds.boom.luff_max_deg)
    assert stroke_m(ds, lo) == 0.0
    assert stroke_max_m(ds) == pytest.approx(cylinder_length_m(ds, hi) - cylinder_length_m(ds, lo), rel=1e-14)
    assert stroke_max_m(ds) > 0.0


@pytest.mark.parametrize("luff_deg", [48.0, 55.0, 64.0, 72.0, 80.0])
def test_lever_arm_is_perpendicular_distance_and_length_derivative(ds, luff_deg):
    """Two independent references: the distance from the pivot to the
    cylinder's line of action (|B x P| / L), and d(length)/d(luff) by a
    central difference (virtual work: force * stroke_rate = torque *
    luff_rate). Central difference with step 1e-6 rad: error ~ L''' d^2 / 6
    ~ 1e-12 m, rounding ~ 1e-16 * 6 m / 1e-6 = 1e-9 m, so 1e-8 relative."""
    ld = ds.luff_drive
    luff = math.radians(luff_deg)
    px, pz = ld.boom_attach_m * math.cos(luff), ld.boom_attach_m * math.sin(luff)
    distance = abs(ld.base_x_m * pz - ld.base_z_m * px) / cylinder_length_m(ds, luff)
    d = 1.0e-6
    derivative = (cylinder_length_m(ds, luff + d) - cylinder_length_m(ds, luff - d)) / (2 * d)
    arm = lever_arm_m(ds, luff)
    assert arm > 0.0  # extending raises the boom
    assert arm == pytest.approx(distance, rel=1e-12)
    assert arm == pytest.approx(derivative, rel=1e-8)


def test_lever_arm_sign_follows_geometry(ds):
    """Base pin moved above the boom line (a layout the datasheet reader
    rejects, built here by hand): the cylinder now pulls the boom down when
    it extends, so the raising moment arm is negative, and the stroke range
    is refused."""
    luff = math.radians(60.0)
    ld = dataclasses.replace(ds.luff_drive, base_x_m=-1.0, base_z_m=4.0)
    flipped = dataclasses.replace(ds, luff_drive=ld)
    px, pz = ld.boom_attach_m * math.cos(luff), ld.boom_attach_m * math.sin(luff)
    ux, uz = px - ld.base_x_m, pz - ld.base_z_m
    norm = math.hypot(ux, uz)
    assert lever_arm_m(flipped, luff) == pytest.approx((px * uz - pz * ux) / norm, rel=1e-14)
    assert lever_arm_m(flipped, luff) < 0.0
    with pytest.raises(ValueError, match="does not lengthen"):
        stroke_max_m(flipped)


@pytest.mark.parametrize("name", ["slew_drive", "luff_drive"])
def test_the_parameter_sets_are_read_from_the_fmus_mapping_file(ds, name):
    """One source of truth: the keys slew_parameters/luff_parameters hand our
    FMU are the mapping file's `key` parameters, and the mapping's twin
    values are the rest of the parameter set."""
    from grabtwin.fmu_bridge import builtin_mapping_path, load_mapping
    from grabtwin.fmus.parameters import LUFF_DATASHEET_KEYS, SLEW_DATASHEET_KEYS

    mapping = load_mapping(builtin_mapping_path(name))
    keys = SLEW_DATASHEET_KEYS if name == "slew_drive" else LUFF_DATASHEET_KEYS
    assert tuple(f"{name}.{k}" for k in keys) == mapping.datasheet_keys
    declared = set(fmu_parameters(name))
    assert {p.variable for p in mapping.parameters} == declared


def test_the_suite_builds_into_a_temporary_cache_of_its_own():
    """tests/conftest.py sets GRABTWIN_CACHE_DIR for the session, before any
    build: nothing lands in ~/.cache, and a subprocess sees the same cache."""
    import os
    import subprocess
    import sys

    from grabtwin.fmus import default_cache_dir

    cache = default_cache_dir()
    assert cache == Path(os.environ["GRABTWIN_CACHE_DIR"])
    assert not cache.resolve().is_relative_to(Path.home().resolve() / ".cache")
    seen = subprocess.run([sys.executable, "-c", "from grabtwin.fmus import default_cache_dir; "
                           "print(default_cache_dir())"], capture_output=True, text=True, check=True).stdout
    assert Path(seen.strip()) == cache
