"""Factor definitions: TOML loading, relative/absolute ranges, validation, unit mapping."""

from __future__ import annotations

import math

import pytest
from test_calibrate_analytic import sample_datasheet

from grabtwin.calibrate.factors import (
    Factor,
    FactorError,
    default_factors,
    load_factors,
)
from grabtwin.io.datasheet import flat_values


@pytest.fixture(scope="module")
def ds():
    return sample_datasheet()


def _write(tmp_path, text: str):
    path = tmp_path / "factors.toml"
    path.write_text(text)
    return path


def test_relative_and_absolute_ranges(tmp_path, ds):
    path = _write(
        tmp_path,
        """
[factors."grab.com_below_attachment_m"]
low = 0.8
high = 1.3
relative = true

[factors."upper_carriage.slew_inertia_kg_m2"]
low = 5.0e5
high = 2.0e6
log_scale = true
levels = 5
""",
    )
    com, inertia = load_factors(path, ds)
    # Sample datasheet: com_below_attachment_m = 3.23 m.
    assert com == Factor("grab.com_below_attachment_m", 0.8 * 3.23, 1.3 * 3.23)
    assert inertia == Factor("upper_carriage.slew_inertia_kg_m2", 5.0e5, 2.0e6, levels=5, log_scale=True)


def test_relative_range_of_negative_value_is_ordered(tmp_path, ds):
    # base_z_m = -1.39 in the sample: 0.9 ... 1.1 of it is [-1.529, -1.251].
    path = _write(tmp_path, '[factors."luff_drive.base_z_m"]\nlow = 0.9\nhigh = 1.1\nrelative = true\n')
    (f,) = load_factors(path, ds)
    assert f.low == pytest.approx(-1.529) and f.high == pytest.approx(-1.251)


@pytest.mark.parametrize(
    "body, needle",
    [
        ('[factors."grab.com_below"]\nlow = 1.0\nhigh = 2.0\n', "not a datasheet key (did you mean 'grab.com_below_attachment_m'?)"),
        ('[factors."grab.mass_kg"]\nlow = 2.0\nhigh = 1.0\n', "low (2.0) must be < high (1.0)"),
        ('[factors."grab.mass_kg"]\nlow = -10.0\nhigh = 1.0e4\n', "must be positive"),
        ('[factors."cable.ropes"]\nlow = 1.0\nhigh = 3.0\n', "integer keys cannot be calibration factors"),
        ('[factors."machine.name"]\nlow = 1.0\nhigh = 3.0\n', "not a number"),
        ('[factors."grab.mass_kg"]\nlow = 1.0e4\n', "missing field(s) ['high']"),
        ('[factors."grab.mass_kg"]\nlow = 1.0e4\nhigh = 2.0e4\nrelativ = true\n', "unknown field(s) ['relativ']"),
        ('[factors."grab.mass_kg"]\nlow = 1.0e4\nhigh = 2.0e4\nlevels = 1\n', "levels must be an integer >= 2"),
        ('[factors."luff_drive.base_x_m"]\nlow = -1.0\nhigh = 1.0\nlog_scale = true\n', "log_scale needs low > 0"),
        # efficiency must stay <= 1: the datasheet's own rule, checked at both ends.
        ('[factors."slew_drive.mech_efficiency"]\nlow = 0.9\nhigh = 1.2\nrelative = true\n', "must satisfy 0 < x <= 1"),
        # Cross-check of the datasheet: the centre of mass must stay inside the 7.69 m grab.
        ('[factors."grab.com_below_attachment_m"]\nlow = 1.0\nhigh = 9.0\n', "must not exceed height_m"),
        ('[other]\nx = 1\n', "unknown top-level key(s) ['other']"),
        ("", "no [factors"),
    ],
)
def test_bad_factor_files_name_file_factor_and_problem(tmp_path, ds, body, needle):
    path = _write(tmp_path, body)
    with pytest.raises(FactorError) as info:
        load_factors(path, ds)
    message = str(info.value)
    assert str(path) in message
    assert needle in message
    if body.startswith("[factors."):
        assert body.split('"')[1] in message  # the factor is named


def test_relative_range_of_zero_value_is_refused(tmp_path, ds):
    from grabtwin.io.datasheet import with_values

    no_damping = with_values(ds, {"upper_carriage.slew_damping_nm_s": 0.0})
    path = _write(tmp_path, '[factors."upper_carriage.slew_damping_nm_s"]\nlow = 0.5\nhigh = 2.0\nrelative = true\n')
    with pytest.raises(FactorError, match="datasheet value of 0 is empty"):
        load_factors(path, no_damping)


def test_unreadable_and_invalid_toml(tmp_path, ds):
    with pytest.raises(FactorError, match="cannot read factor file"):
        load_factors(tmp_path / "missing.toml", ds)
    with pytest.raises(FactorError, match="not valid TOML"):
        load_factors(_write(tmp_path, "[factors\n"), ds)


def test_default_factors_cover_the_uncertain_parameters(ds):
    factors = default_factors(ds)
    keys = {f.key for f in factors}
    # The sample README's uncertain quantities.
    assert keys == {
        "upper_carriage.slew_inertia_kg_m2",
        "upper_carriage.slew_friction_nm",
        "upper_carriage.slew_damping_nm_s",
        "slew_drive.bulk_modulus_pa",
        "luff_drive.bulk_modulus_pa",
        "slew_drive.line_volume_m3",
        "luff_drive.line_volume_m3",
        "cable.axial_stiffness_n",
        "grab.inertia_scale",
        "grab.com_below_attachment_m",
        "boom.lateral_stiffness_n_m",
    }
    values = flat_values(ds)
    for f in factors:
        if f.key not in values:  # the sample leaves the boom rigid: the absolute band, from its stiff end
            assert (f.low, f.high, f.start) == (1e5, 1e7, 1e7) and f.log_scale
            continue
        ballpark = values[f.key]
        # Each band contains the ballpark and spans "tens of percent" (at least +-20 %).
        assert f.low < ballpark < f.high
        assert f.low <= 0.8 * ballpark and f.high >= 1.2 * ballpark
    # Geometry and masses are close: not factors.
    assert not any(k.endswith(("_kg", "length_m", "height_m", "width_m")) for k in keys)


@pytest.mark.parametrize("log_scale", [False, True])
def test_unit_mapping_round_trips_and_hits_bounds_exactly(log_scale):
    f = Factor("grab.inertia_scale", 0.5, 2.0, log_scale=log_scale)
    assert f.from_unit(0.0) == 0.5 and f.from_unit(1.0) == 2.0
    assert f.from_unit(-0.3) == 0.5 and f.from_unit(1.7) == 2.0  # bounds are hard
    for u in (0.1, 0.37, 0.5, 0.99):
        assert f.to_unit(f.from_unit(u)) == pytest.approx(u, abs=1e-14)
    # Log scale: u = 0.5 is the geometric mean, sqrt(0.5 * 2) = 1; linear: the arithmetic mean 1.25.
    assert f.from_unit(0.5) == pytest.approx(1.0 if log_scale else 1.25, rel=1e-14)


def test_factor_rejects_bad_construction():
    with pytest.raises(FactorError, match="low"):
        Factor("grab.mass_kg", 2.0, 1.0)
    with pytest.raises(FactorError, match="finite"):
        Factor("grab.mass_kg", 1.0, math.inf)
    with pytest.raises(FactorError, match="section.key"):
        Factor("mass_kg", 1.0, 2.0)


LATERAL = "boom.lateral_stiffness_n_m"


def test_a_key_the_datasheet_leaves_out_takes_its_if_absent_band(tmp_path, ds):
    from grabtwin.calibrate.factors import starting_values
    from grabtwin.io.datasheet import with_values

    body = f'[factors."{LATERAL}"]\nlow = 0.5\nhigh = 2.0\nrelative = true\nlog_scale = true\n'
    # Left out (a rigid boom): nothing to scale, the file must say where to search.
    path = _write(tmp_path, body)
    with pytest.raises(FactorError) as info:
        load_factors(path, ds)
    assert str(path) in str(info.value) and LATERAL in str(info.value) and "if_absent" in str(info.value)
    path = _write(tmp_path, body + "if_absent = { low = 1e5, high = 1e7, start = 1e7 }\n")
    (f,) = load_factors(path, ds)
    assert (f.low, f.high, f.start, f.log_scale) == (1e5, 1e7, 1e7, True)
    assert LATERAL not in flat_values(ds) and starting_values(ds, [f])[LATERAL] == 1e7
    # Given in the datasheet: relative to its value, the if_absent band unused.
    (f,) = load_factors(path, with_values(ds, {LATERAL: 4e5}))
    assert (f.low, f.high, f.start) == (2e5, 8e5, None)


@pytest.mark.parametrize("band, needle", [
    ("{ low = 1e5, high = 1e7 }", "if_absent must be a table of exactly low, high, start"),
    ("{ low = 1e5, high = 1e7, start = 1e8 }", "start must lie in [low, high]"),
    ("{ low = 1e5, high = 1e7, start = true }", "if_absent.start must be a finite number"),
    ("{ low = 1e5, high = 1e11, start = 1e7 }", "must be at most 1e+09 N/m"),  # the datasheet's own bound
    ("7", "if_absent must be a table"),
])
def test_a_bad_if_absent_band_is_refused_naming_the_factor(tmp_path, ds, band, needle):
    path = _write(tmp_path, f'[factors."{LATERAL}"]\nlow = 1e5\nhigh = 1e7\nif_absent = {band}\n')
    with pytest.raises(FactorError) as info:
        load_factors(path, ds)
    assert str(path) in str(info.value) and LATERAL in str(info.value) and needle in str(info.value)
