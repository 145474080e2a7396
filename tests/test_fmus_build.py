"""Building the drive FMUs: compile cleanly, validate, run, cache by content."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

import grabtwin.fmus
from grabtwin.fmus import build
from grabtwin.fmus.build import FmuBuildError, build_fmu, compile_shared_library, default_cache_dir, fmu_key
from grabtwin.fmus.parameters import luff_parameters, slew_parameters, stroke_max_m
from grabtwin.io.datasheet import load_datasheet

NAMES = ("slew_drive", "luff_drive")
PACKAGE_DIR = Path(grabtwin.fmus.__file__).resolve().parent
SAMPLE_DATASHEET = PACKAGE_DIR.parent / "data" / "sample" / "sample-01-slew90-L05.toml"


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    # Shared with test_fmus_physics.py: one build per FMU in the session.
    return tmp_path_factory.getbasetemp() / "fmu-cache"


@pytest.fixture(scope="module")
def built(cache) -> dict[str, Path]:
    return {name: build_fmu(name, cache) for name in NAMES}


def copy_sources(dst: Path) -> Path:
    """A private copy of the FMU source tree (model dirs and common/)."""
    for sub in (*NAMES, "common"):
        shutil.copytree(PACKAGE_DIR / sub, dst / sub)
    return dst


@pytest.mark.parametrize("name", NAMES)
def test_sources_compile_without_warnings(tmp_path, name):
    """-Wall -Wextra -pedantic clean: any warning fails the build here."""
    diagnostics = compile_shared_library(
        name, tmp_path / f"{name}.so", extra_flags=("-Werror", "-pedantic")
    )
    assert diagnostics.strip() == ""


@pytest.mark.parametrize("name", NAMES)
def test_fmu_passes_fmpy_validation(built, name):
    assert validate_fmu(str(built[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_fmu_archive_layout(built, name):
    identifier = build.MODEL_IDENTIFIERS[name]
    with zipfile.ZipFile(built[name]) as zf:
        names = set(zf.namelist())
    assert f"binaries/linux64/{identifier}.so" in names
    assert "modelDescription.xml" in names
    assert f"sources/{name}.c" in names
    assert {"sources/fmu_base.h", "sources/fmu_fmi2_cs.h", "sources/hydraulics.h"} <= names
    # FMI headers are the importer's, not ours to ship
    assert not any(n.endswith("fmi2Functions.h") for n in names)


def test_slew_fmu_runs_standalone_with_valve_step(built):
    """fmpy's own master, valve stepped to 0.6 at 0.5 s, carriage held: the
    fed line rises, nothing is NaN, all within tank..relief."""
    ds = load_datasheet(SAMPLE_DATASHEET)
    sd = ds.slew_drive
    signal = np.array([(0.0, 0.0), (0.5, 0.0), (0.5, 0.6), (3.0, 0.6)], dtype=[("time", float), ("valve_cmd", float)])
    params = slew_parameters(ds, p_a_start=5.0e6, p_b_start=5.0e6)
    result = simulate_fmu(
        str(built["slew_drive"]), stop_time=3.0, step_size=1e-3, output_interval=1e-3,
        start_values=params, input=signal, output=["torque", "p_a", "p_b", "spool"],
    )
    for column in ("torque", "p_a", "p_b", "spool"):
        assert np.all(np.isfinite(result[column])), column
    for column in ("p_a", "p_b"):
        assert np.all(result[column] >= sd.tank_pressure_pa) and np.all(result[column] <= sd.relief_pressure_pa)
    before = result["time"] < 0.5
    assert np.all(result["spool"][before] == 0.0)
    assert result["p_a"][-1] > 0.95 * sd.supply_pressure_pa
    assert result["torque"][-1] > 0.0


def test_luff_fmu_runs_standalone_with_valve_step(built):
    ds = load_datasheet(SAMPLE_DATASHEET)
    ld = ds.luff_drive
    signal = np.array([(0.0, 0.0), (0.5, 0.0), (0.5, -0.6), (3.0, -0.6)], dtype=[("time", float), ("valve_cmd", float)])
    s_max = stroke_max_m(ds)
    params = luff_parameters(ds, stroke_max_m=s_max, p_piston_start=1.0e7, p_rod_start=3.0e6)
    params["stroke"] = 0.4 * s_max  # inputs without a signal keep their start value
    result = simulate_fmu(
        str(built["luff_drive"]), stop_time=3.0, step_size=1e-3, output_interval=1e-3,
        start_values=params, input=signal, output=["force", "p_piston", "p_rod", "spool"],
    )
    for column in ("force", "p_piston", "p_rod", "spool"):
        assert np.all(np.isfinite(result[column])), column
    for column in ("p_piston", "p_rod"):
        assert np.all(result[column] >= ld.tank_pressure_pa) and np.all(result[column] <= ld.relief_pressure_pa)
    assert result["p_rod"][-1] == pytest.approx(ld.supply_pressure_pa, rel=1e-6)
    assert result["force"][-1] < 0.0


def test_second_build_is_a_cache_hit(cache, built, monkeypatch):
    def no_compile(*args, **kwargs):
        raise AssertionError("build_fmu recompiled although the cache holds this build")

    monkeypatch.setattr(build, "_compile", no_compile)
    for name in NAMES:
        before = built[name].stat().st_mtime_ns
        assert build_fmu(name, cache) == built[name]
        assert built[name].stat().st_mtime_ns == before
        assert built[name].name == f"{name}-{fmu_key(name)}.fmu"


def test_changed_source_byte_changes_key_and_builds_anew(tmp_path, cache, built):
    root = copy_sources(tmp_path / "src")
    assert fmu_key("slew_drive", root) == fmu_key("slew_drive")  # the key is of content, not of location
    source = root / "slew_drive" / "slew_drive.c"
    source.write_bytes(source.read_bytes() + b" ")
    assert fmu_key("slew_drive", root) != fmu_key("slew_drive")
    assert fmu_key("luff_drive", root) == fmu_key("luff_drive")  # not a shared source

    header = root / "common" / "hydraulics.h"
    header.write_bytes(header.read_bytes().replace(b"1.0e-2", b"2.0e-2", 1))
    assert fmu_key("luff_drive", root) != fmu_key("luff_drive")  # a shared header

    rebuilt = build_fmu("slew_drive", cache, source_root=root)
    assert rebuilt != built["slew_drive"] and rebuilt.is_file()
    assert built["slew_drive"].is_file()  # the old build stays valid for the old sources


def test_key_covers_model_description(tmp_path):
    root = copy_sources(tmp_path / "src")
    xml = root / "luff_drive" / "modelDescription.xml"
    xml.write_text(xml.read_text().replace('stopTime="5.0"', 'stopTime="6.0"'))
    assert fmu_key("luff_drive", root) != fmu_key("luff_drive")


def test_key_covers_compiler_version_and_flags(monkeypatch):
    key = fmu_key("slew_drive")
    monkeypatch.setattr(build, "CFLAGS", (*build.CFLAGS, "-DEXTRA"))
    assert fmu_key("slew_drive") != key
    monkeypatch.undo()
    monkeypatch.setattr(build, "compiler_version", lambda compiler="gcc": "gcc (imaginary) 99.0")
    assert fmu_key("slew_drive") != key


def test_interrupted_build_leaves_no_fmu(tmp_path, monkeypatch):
    """A build that dies while writing the archive leaves neither a cached
    FMU nor a stray temporary; the next build succeeds."""
    cache = tmp_path / "cache"
    original_write = zipfile.ZipFile.write
    calls = {"n": 0}

    def failing_write(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # as if the user pressed Ctrl-C mid-archive
        return original_write(self, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "write", failing_write)
    with pytest.raises(KeyboardInterrupt):
        build_fmu("luff_drive", cache)
    assert list((cache / "fmus").iterdir()) == []

    monkeypatch.undo()
    path = build_fmu("luff_drive", cache)
    assert [p.name for p in (cache / "fmus").iterdir()] == [path.name]
    assert validate_fmu(str(path)) == []


def test_missing_gcc_is_a_clear_error(tmp_path, monkeypatch):
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    with pytest.raises(FmuBuildError, match="gcc.*not found on PATH"):
        build_fmu("slew_drive", tmp_path / "cache")


def test_compile_error_reports_the_compiler_output(tmp_path):
    root = copy_sources(tmp_path / "src")
    source = root / "luff_drive" / "luff_drive.c"
    source.write_text(source.read_text() + "\nthis is not C;\n")
    with pytest.raises(FmuBuildError, match="luff_drive.c.*failed") as info:
        build_fmu("luff_drive", tmp_path / "cache", source_root=root)
    assert "error" in str(info.value)
    assert not (tmp_path / "cache" / "fmus").exists() or list((tmp_path / "cache" / "fmus").iterdir()) == []


def test_guid_mismatch_between_source_and_xml_is_caught(tmp_path):
    root = copy_sources(tmp_path / "src")
    xml = root / "slew_drive" / "modelDescription.xml"
    xml.write_text(xml.read_text().replace("{baa0ebc3", "{00000000"))
    with pytest.raises(FmuBuildError, match="MODEL_GUID"):
        build_fmu("slew_drive", tmp_path / "cache", source_root=root)


def test_unknown_fmu_name():
    with pytest.raises(FmuBuildError, match="unknown FMU 'hoist_drive'"):
        build_fmu("hoist_drive")


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("GRABTWIN_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("GRABTWIN_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / ".cache" / "grabtwin"
