"""The swing-mode map over the operating range (grabtwin.assist.mode_survey,
``grabtwin modes``): the linear model against the twin's own free swing at
every point of a small grid on both engines, the engines against each other,
the pressure gains, the map's files and interpolation, the command."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from grabtwin.assist.mode_survey import Axis, free_swing, parse_axis, survey
from grabtwin.cli import main
from grabtwin.io.datasheet import load_datasheet
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.replay import ReplayOptions
from grabtwin.twin.swing_modes import (
    MODES,
    QUANTITIES,
    SwingFrequencyMap,
    in_plane_gain,
    measure_interpolation_error,
    rebuilt_mode_values,
)

SAMPLE = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"
DS = load_datasheet(SAMPLE)
COLUMNS = ["backend", "cable_length", "luff_angle", "mode", "freq_hz", "damping_ratio", "dp_slew_pa_per_m",
           "p_luff_piston_pa_per_m"]
# 5, 14.1, 40 m x 55, 75 deg: one and two and four rope segments.
CABLE = Axis(5.0, 40.0, 3)
LUFF = Axis(math.radians(55.0), math.radians(75.0), 2)

# Linear model against the free swing with ideal drives, measured over this
# grid (the same on both engines): frequencies first modes 5.2e-7, second
# 1.9e-5 (up to 4.5e-5 at 100 m, 3.1e-5 at 1 m); damping ratios 1.7e-7 and
# 2.4e-6 (6e-5 at 1 m); in-plane pressure gains 6.2e-4 (radial_1), 2.9e-4
# (tangential_2), 3.5e-3 (radial_2: its luff piston gain is small beside
# the bounce and drive modes in the same pressure). The bound on the
# frequency is 0.2 %.
FREQ_TOL = {"tangential_1": 2e-6, "radial_1": 2e-6, "tangential_2": 5e-5, "radial_2": 5e-5}
ZETA_TOL = {"tangential_1": 1e-6, "radial_1": 1e-6, "tangential_2": 1e-5, "radial_2": 1e-5}
GAIN_TOL = {"tangential_1": 1e-4, "radial_1": 2e-3, "tangential_2": 1e-3, "radial_2": 7e-3}
# Engines: measured frequencies within 2.4e-7 (radial_2); gains within
# 6.9e-4 (radial_1's luff gain at 40 m and 55 deg, since a fresh install of
# 2026-12-21: numpy 2.4.6, scipy 1.17.1, pybullet 3.2.7, with MuJoCo 3.17 and
# 4.2 alike; it was 1.7e-4, radial_2's, before), the rest below 4e-7. The
# default grid's survey has them within 8.9e-4 (BENCHMARKS.md); the issue's
# bound, 1e-4, is on the frequencies.
ENGINE_FREQ_TOL = 1e-6
ENGINE_GAIN_TOL = 1e-3


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    return survey(DS, tmp_path_factory.mktemp("modes"), cable=CABLE, luff=LUFF, backends=("pybullet", "mujoco"))


def _rel(a, b):
    return abs(a / b - 1.0)


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_linear_model_matches_the_free_swing_at_every_grid_point(result, backend):
    measured, linear = result.maps[backend].values, result.linear.values
    assert measured.shape == (3, 2, 4, 4)
    for k, name in enumerate(MODES):
        g = QUANTITIES.index(in_plane_gain(name))
        for i in range(3):
            for j in range(2):
                m, lin = measured[i, j, k], linear[i, j, k]
                where = (name, result.linear.cable_lengths_m[i], result.linear.luffs_rad[j])
                assert _rel(lin[0], m[0]) < FREQ_TOL[name] < 2e-3, where
                assert abs(lin[1] - m[1]) < ZETA_TOL[name], where
                assert _rel(lin[g], m[g]) < GAIN_TOL[name], where
    # The other plane's pressure: zero in the linear model, and in the free
    # swing at most 4.9e-4 of the in-plane gain here (1.7e-3 on the default grid) (a tangential second mode's
    # second-order trace in the luff pressure; a radial mode leaves Δp_slew at
    # exactly zero).
    cross = result.summary["backends"][backend]["cross_plane_gain_max"]
    assert cross < 1e-3
    radial = [MODES.index("radial_1"), MODES.index("radial_2")]
    assert np.all(measured[:, :, radial, QUANTITIES.index("dp_slew_pa_per_m")] == 0.0)


def test_the_engines_agree(result):
    a, b = result.maps["pybullet"].values, result.maps["mujoco"].values
    f, z = QUANTITIES.index("freq_hz"), QUANTITIES.index("damping_ratio")
    assert np.max(np.abs(a[..., f] / b[..., f] - 1.0)) < ENGINE_FREQ_TOL
    assert np.max(np.abs(a[..., z] - b[..., z])) < 1e-6
    for k, name in enumerate(MODES):
        g = QUANTITIES.index(in_plane_gain(name))
        assert np.max(np.abs(a[:, :, k, g] / b[:, :, k, g] - 1.0)) < ENGINE_GAIN_TOL, name
    dev = result.summary["engines"]["max_deviation"]
    assert max(abs(dev[m]["freq_hz"]["max"]) for m in MODES) < ENGINE_FREQ_TOL


def test_files_round_trip(result):
    out = result.out_dir
    with (out / "modes.csv").open(newline="") as f:
        reader = csv.reader(f)
        assert next(reader) == COLUMNS
        rows = list(reader)
    assert len(rows) == 2 * 3 * 2 * 4
    table = pq.read_table(out / "modes.parquet").to_pylist()
    assert list(table[0]) == COLUMNS
    for text, row in zip(rows, table):
        assert text[0] == row["backend"] and text[3] == row["mode"]
        assert [float(x) for x in text[1:3] + text[4:]] == [row[c] for c in COLUMNS[1:3] + COLUMNS[4:]]
    summary = json.loads((out / "modes.json").read_text())
    assert set(summary["backends"]) == {"pybullet", "mujoco"} and "engines" in summary
    assert summary["grid"]["luff_angle_rad"] == pytest.approx([math.radians(55.0), math.radians(75.0)])
    for png in ("frequency.png", "pressure_gain.png"):
        assert (out / png).stat().st_size > 10_000
    for backend in ("pybullet", "mujoco"):
        loaded = SwingFrequencyMap.load(out, backend)
        assert np.array_equal(loaded.values, result.maps[backend].values)
        assert loaded.origin.backend == backend and loaded.interpolation_error == summary["interpolation_error"]
        # On the grid the map answers its rows.
        length, luff = loaded.cable_lengths_m[1], loaded.luffs_rad[1]
        v = loaded.values_at(length, luff)
        assert v["radial_2"].freq_hz == pytest.approx(loaded.values[1, 1, 3, 0], rel=1e-12)
        assert loaded.at(length, luff) == pytest.approx(tuple(loaded.values[1, 1, :2, 0]), rel=1e-12)
    (out / "modes.parquet").rename(out / "hidden.parquet")
    try:
        assert np.array_equal(SwingFrequencyMap.load(out).values, result.maps["pybullet"].values)
    finally:
        (out / "hidden.parquet").rename(out / "modes.parquet")
    with pytest.raises(ValueError, match="no rows of backend 'bullet'"):
        SwingFrequencyMap.load(out, "bullet")


# -- interpolation ------------------------------------------------------------------

def test_map_of_a_built_twin_interpolates_every_quantity_within_its_claim():
    """The live runtime's map (one built twin, 32 x 7 over log L x luff):
    measured at the cell centres against the direct linearisation, sample
    machine built at 5 m: frequencies 5.6e-6, damping ratios 4.1e-7,
    Δp_slew 8.4e-6, luff piston 2.6e-5 (at 40 m: 6.9e-6, 4.9e-6, 1.9e-5,
    5.0e-5)."""
    for built, freq, zeta, gain in ((5.0, 1e-5, 1e-6, 5e-5), (40.0, 1e-5, 1e-5, 1e-4)):
        model = mechanical_model(DS, built)
        fmap = SwingFrequencyMap.for_twin(DS, model, 1.1, ReplayOptions())
        assert fmap.origin.built_m == built and fmap.origin.luff0_rad == 1.1
        errors = measure_interpolation_error(
            fmap, lambda length, luff: rebuilt_table(model, fmap, length, luff))
        for name in MODES:
            assert errors[name]["freq_hz"] < freq, (built, name)
            assert errors[name]["damping_ratio"] < zeta, (built, name)
            assert errors[name][in_plane_gain(name)] < gain, (built, name)


def rebuilt_table(model, fmap, length, luff):
    from grabtwin.twin.swing_modes import mode_values

    v = mode_values(DS, model, luff, length, drives=fmap.drives)
    return np.array([v[name].as_tuple() for name in MODES])


def test_survey_grid_interpolation_error():
    """The survey's configuration (the twin built at each grid length) on
    the default grid, 12 log-spaced lengths 1-100 m x 5 angles 48-80 deg:
    first modes 2.8e-4, second-mode frequencies 5.0e-4, damping ratios
    3.0e-5, first modes' pressure gains 3.3e-4. The second modes' gains per
    metre of grab swing are not interpolable there (68 % and 32 % off): at
    60-90 m the second mode's node passes through the grab, and its gain
    per metre of grab swing through a pole."""
    lengths = Axis(1.0, 100.0, 12).values(log=True)
    luffs = Axis(math.radians(48.0), math.radians(80.0), 5).values(log=False)
    fmap = SwingFrequencyMap.for_datasheet(DS, lengths, luffs)

    def exact(length, luff):
        v = rebuilt_mode_values(DS, length, luff)
        return np.array([v[name].as_tuple() for name in MODES])

    errors = measure_interpolation_error(fmap, exact)
    for name in MODES:
        assert errors[name]["freq_hz"] < (4e-4 if name.endswith("1") else 7e-4), name
        assert errors[name]["damping_ratio"] < 5e-5, name
    assert errors["tangential_1"]["dp_slew_pa_per_m"] < 5e-4
    assert errors["radial_1"]["p_luff_piston_pa_per_m"] < 2e-4
    assert errors["tangential_2"]["dp_slew_pa_per_m"] > 0.1


def test_single_point_axes_answer_their_point():
    fmap = SwingFrequencyMap.for_datasheet(DS, [12.0], [1.0, 1.2])
    assert fmap.values_at(30.0, 1.0)["tangential_1"].freq_hz == pytest.approx(fmap.values[0, 0, 0, 0], rel=1e-12)
    mid = fmap.values_at(12.0, 1.1)["radial_1"].freq_hz
    assert min(fmap.values[0, :, 1, 0]) <= mid <= max(fmap.values[0, :, 1, 0])


# -- the FMU drives --------------------------------------------------------------------

def test_full_hydraulics_first_modes_within_the_bound_second_radial_not():
    """With the FMU drives the linear model takes their PID as an ideal
    actuator. Measured (PyBullet), linear / free swing - 1: at 5 m, 55 deg
    tangential_1 +4.5e-4, radial_1 +1.5e-4, radial_2 -1.2e-2; at 1 m, 48 deg
    tangential_1 +9.0e-4, radial_2 +2.6e-2. The first modes hold the 0.2 %,
    the radial second mode does not (the map's rows are the free swing's)."""
    luff = math.radians(55.0)
    lin = rebuilt_mode_values(DS, 5.0, luff, hydraulics="full")
    # (tangential_1 is left to the survey: its FMU runs cost 10 s here.)
    fit = free_swing(DS, 5.0, luff, "radial_1", backend="pybullet", hydraulics="full")
    assert _rel(lin["radial_1"].freq_hz, fit.freq_hz) < 5e-4 < 2e-3
    fit = free_swing(DS, 5.0, luff, "radial_2", backend="pybullet", hydraulics="full")
    assert _rel(lin["radial_2"].freq_hz, fit.freq_hz) > 5e-3


# -- the command ---------------------------------------------------------------------------

def test_command_end_to_end(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["modes", str(SAMPLE), "--out", str(out), "--cable-length", "8:8:1", "--luff", "50:70:2"]) == 0
    printed = capsys.readouterr().out
    assert "tangential_1" in printed and "files in" in printed
    with (out / "modes.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == COLUMNS and len(rows) == 2 * 4
    assert {r["backend"] for r in rows} == {"pybullet"}
    assert sorted({float(r["luff_angle"]) for r in rows}) == pytest.approx([math.radians(50), math.radians(70)])
    assert pq.read_table(out / "modes.parquet").num_rows == 8
    fmap = SwingFrequencyMap.load(out)
    f_t, f_r = fmap.at(8.0, math.radians(60.0))
    assert 0.1 < f_r < f_t * 1.01 < 0.2
    assert (out / "frequency.png").is_file() and (out / "pressure_gain.png").is_file()


@pytest.mark.parametrize("option, value, message", [
    ("--cable-length", "5:40", "--cable-length '5:40': expected MIN:MAX:N"),
    ("--cable-length", "40:5:3", "--cable-length '40:5:3': MIN must be below MAX"),
    ("--cable-length", "0.5:40:3", "--cable-length 0.5..40 m: outside the datasheet's"),
    ("--luff", "50:60:0", "--luff '50:60:0': N must be >= 1"),
    ("--luff", "40:60:3", "--luff 40..60 deg: outside the datasheet's"),
    ("--luff", "a:60:3", "--luff 'a:60:3': MIN and MAX must be numbers"),
])
def test_bad_grid_is_exit_2_with_one_line(tmp_path, capsys, option, value, message):
    assert main(["modes", str(SAMPLE), "--out", str(tmp_path), option, value]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_axis_parsing_is_si():
    a = parse_axis("48:80:5", option="--luff", unit="deg", scale=math.pi / 180.0)
    assert a.values(log=False)[0] == pytest.approx(math.radians(48.0)) and a.points == 5
    assert Axis(1.0, 100.0, 3).values(log=True) == pytest.approx((1.0, 10.0, 100.0))
    assert Axis(1.0, 100.0, 12).values(log=True)[-1] == 100.0
