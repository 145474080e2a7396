"""Datasheet reader/writer: every rule of spec/datasheet.md plus the cross-field checks."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path

import pytest
import tomli_w

from grabtwin.io.datasheet import (
    Datasheet,
    DatasheetError,
    flat_values,
    load_datasheet,
    parse_datasheet,
    save_datasheet,
    with_values,
)
from grabtwin.model.parameters import mechanical_model

SAMPLES = sorted((Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample").glob("*.toml"))
SAMPLE = SAMPLES[0]

OPTIONAL_DEFAULTS = {
    ("machine", "gravity_m_s2"): 9.81,
    ("upper_carriage", "slew_friction_nm"): 0.0,
    ("upper_carriage", "slew_damping_nm_s"): 0.0,
    ("grab", "inertia_scale"): 1.0,
    ("slew_drive", "mech_efficiency"): 1.0,
    ("slew_drive", "leakage_m3_s_pa"): 0.0,
    ("slew_drive", "tank_pressure_pa"): 0.0,
    ("slew_drive", "valve_time_constant_s"): 0.05,
    ("luff_drive", "tank_pressure_pa"): 0.0,
    ("luff_drive", "valve_time_constant_s"): 0.05,
}


def sample_mapping() -> dict:
    return tomllib.loads(SAMPLE.read_text(encoding="utf-8"))


def write(tmp_path: Path, mapping: dict, name: str = "machine.toml") -> Path:
    path = tmp_path / name
    path.write_text(tomli_w.dumps(mapping), encoding="utf-8")
    return path


def load_error(tmp_path: Path, mapping: dict) -> str:
    path = write(tmp_path, mapping)
    with pytest.raises(DatasheetError) as info:
        load_datasheet(path)
    message = str(info.value)
    assert str(path) in message
    return message


def with_key(section: str, key: str, value) -> dict:
    mapping = sample_mapping()
    mapping[section][key] = value
    return mapping


# --- positive -------------------------------------------------------------

@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_every_bundled_sample_loads_with_its_values(path):
    ds = load_datasheet(path)
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    assert ds.source == str(path)
    for dotted, value in flat_values(ds).items():
        section, key = dotted.split(".")
        assert value == raw[section][key]
    assert type(ds.cable.ropes) is int and type(ds.slew_drive.motors) is int


# Keys grabtwin adds to the shared contract (docs/spec/datasheet.md says so),
# optional, their absence meaning something: the shared sample has none.
GRABTWIN_KEYS = {("boom", "lateral_stiffness_n_m"), ("upper_carriage", "slew_friction_stiffness_nm_rad")}


def test_dataclass_fields_are_the_toml_keys_verbatim():
    # The sample lists every key of the shared spec, so the dataclasses must
    # match it key for key and in order, grabtwin's own keys after them.
    raw = sample_mapping()
    ds = load_datasheet(SAMPLE)
    sections = [f.name for f in dataclasses.fields(Datasheet) if f.name != "source"]
    assert sections == list(raw)
    for section in sections:
        fields = [f.name for f in dataclasses.fields(getattr(ds, section))]
        ours = [k for k in fields if (section, k) in GRABTWIN_KEYS]
        assert fields == list(raw[section]) + ours
        assert all(getattr(getattr(ds, section), k) is None for k in ours)


def test_a_lateral_boom_stiffness_loads_saves_and_stays_out_when_absent(tmp_path):
    ds = load_datasheet(write(tmp_path, with_key("boom", "lateral_stiffness_n_m", 3.2e5)))
    assert ds.boom.lateral_stiffness_n_m == 3.2e5
    save_datasheet(ds, tmp_path / "again.toml")
    assert load_datasheet(tmp_path / "again.toml") == dataclasses.replace(ds, source=str(tmp_path / "again.toml"))
    rigid = load_datasheet(SAMPLE)
    save_datasheet(rigid, tmp_path / "rigid.toml")
    assert "lateral_stiffness_n_m" not in (tmp_path / "rigid.toml").read_text()
    assert "boom.lateral_stiffness_n_m" not in flat_values(rigid)
    assert with_values(rigid, {"boom.lateral_stiffness_n_m": 4e5}).boom.lateral_stiffness_n_m == 4e5
    with pytest.raises(DatasheetError, match=r"\[boom\] lateral_stiffness_n_m: must be at least 1000 N/m"):
        load_datasheet(write(tmp_path, with_key("boom", "lateral_stiffness_n_m", 3.2)))


def test_a_sticking_slew_ring_loads_saves_and_needs_its_friction(tmp_path):
    ds = load_datasheet(write(tmp_path, with_key("upper_carriage", "slew_friction_stiffness_nm_rad", 1e8)))
    assert ds.upper_carriage.slew_friction_stiffness_nm_rad == 1e8
    save_datasheet(ds, tmp_path / "again.toml")
    assert load_datasheet(tmp_path / "again.toml") == dataclasses.replace(ds, source=str(tmp_path / "again.toml"))
    sliding = load_datasheet(SAMPLE)
    save_datasheet(sliding, tmp_path / "sliding.toml")
    assert "slew_friction_stiffness_nm_rad" not in (tmp_path / "sliding.toml").read_text()
    assert "upper_carriage.slew_friction_stiffness_nm_rad" not in flat_values(sliding)
    assert mechanical_model(ds, 10.0).slew_friction_stiffness_nm_rad == 1e8
    assert mechanical_model(sliding, 10.0).slew_friction_stiffness_nm_rad is None
    with pytest.raises(DatasheetError, match=r"\[upper_carriage\] slew_friction_stiffness_nm_rad: must be at least"):
        load_datasheet(write(tmp_path, with_key("upper_carriage", "slew_friction_stiffness_nm_rad", 3.0)))
    frictionless = with_key("upper_carriage", "slew_friction_stiffness_nm_rad", 1e8)
    frictionless["upper_carriage"]["slew_friction_nm"] = 0.0
    with pytest.raises(DatasheetError, match=r"slew_friction_stiffness_nm_rad: needs slew_friction_nm > 0"):
        load_datasheet(write(tmp_path, frictionless))


def test_optional_keys_get_the_spec_defaults(tmp_path):
    mapping = sample_mapping()
    for section, key in OPTIONAL_DEFAULTS:
        del mapping[section][key]
    del mapping["boom"]["com_from_pivot_m"]
    ds = load_datasheet(write(tmp_path, mapping))
    for (section, key), default in OPTIONAL_DEFAULTS.items():
        assert getattr(getattr(ds, section), key) == default, (section, key)
    assert ds.boom.com_from_pivot_m == pytest.approx(mapping["boom"]["length_m"] / 2, rel=1e-15)


def test_integer_for_a_float_key_is_accepted_as_float(tmp_path):
    ds = load_datasheet(write(tmp_path, with_key("slew_drive", "gear_ratio", 181)))
    assert ds.slew_drive.gear_ratio == 181.0 and type(ds.slew_drive.gear_ratio) is float


@pytest.mark.parametrize("key,value", [("base_x_m", -0.1), ("base_z_m", -0.5)])
def test_cylinder_base_coordinates_may_be_negative(tmp_path, key, value):
    # Base pin at (-0.1, -1.39) or (0.81, -0.5): bx sin(luff) - bz cos(luff) > 0
    # at 48 and 80 deg, so the cylinder still lengthens as the boom rises and
    # only the sign rule is exercised here.
    ds = load_datasheet(write(tmp_path, with_key("luff_drive", key, value)))
    assert getattr(ds.luff_drive, key) == value


@pytest.mark.parametrize("section,key", [("upper_carriage", "slew_friction_nm"),
                                         ("upper_carriage", "slew_damping_nm_s"),
                                         ("slew_drive", "leakage_m3_s_pa"),
                                         ("slew_drive", "tank_pressure_pa"),
                                         ("luff_drive", "tank_pressure_pa")])
def test_keys_allowed_to_be_zero(tmp_path, section, key):
    ds = load_datasheet(write(tmp_path, with_key(section, key, 0.0)))
    assert getattr(getattr(ds, section), key) == 0.0


def test_mech_efficiency_of_one_is_allowed(tmp_path):
    assert load_datasheet(write(tmp_path, with_key("slew_drive", "mech_efficiency", 1.0))).slew_drive.mech_efficiency == 1.0


def test_save_then_load_round_trip_is_equal(tmp_path):
    ds = load_datasheet(SAMPLE)
    ds = with_values(ds, {"grab.mass_kg": 12345.678901234567, "boom.luff_min_deg": 0.1 + 0.2})
    path = tmp_path / "out.toml"
    save_datasheet(ds, path)
    back = load_datasheet(path)
    assert back == ds
    assert back.source == str(path)
    assert flat_values(back) == flat_values(ds)  # bit-exact floats, ints stay ints


def test_save_writes_resolved_defaults(tmp_path):
    mapping = sample_mapping()
    del mapping["grab"]["inertia_scale"]
    ds = load_datasheet(write(tmp_path, mapping))
    out = tmp_path / "out.toml"
    save_datasheet(ds, out)
    assert tomllib.loads(out.read_text(encoding="utf-8"))["grab"]["inertia_scale"] == 1.0


def test_save_refuses_an_invalid_hand_built_datasheet(tmp_path):
    ds = load_datasheet(SAMPLE)
    broken = dataclasses.replace(ds, grab=dataclasses.replace(ds.grab, mass_kg=-1.0))
    out = tmp_path / "out.toml"
    with pytest.raises(DatasheetError, match=r"out\.toml: \[grab\] mass_kg: must be positive \(got -1\.0\)"):
        save_datasheet(broken, out)
    assert not out.exists()


def test_flat_values_lists_every_key_once():
    ds = load_datasheet(SAMPLE)
    flat = flat_values(ds)
    raw = sample_mapping()
    assert list(flat) == [f"{s}.{k}" for s in raw for k in raw[s]]
    assert flat["machine.name"] == raw["machine"]["name"]


def test_with_values_changes_only_the_named_key():
    ds = load_datasheet(SAMPLE)
    new = with_values(ds, {"grab.mass_kg": 12000.0, "cable.ropes": 4})
    assert new.grab.mass_kg == 12000.0 and new.cable.ropes == 4
    assert ds.grab.mass_kg == 11500.0  # the original is untouched
    changed = {k for k in flat_values(ds) if flat_values(ds)[k] != flat_values(new)[k]}
    assert changed == {"grab.mass_kg", "cable.ropes"}


# --- errors: structure ------------------------------------------------------

def test_unknown_section_is_named(tmp_path):
    mapping = sample_mapping()
    mapping["hoist"] = {"speed_m_s": 1.0}
    assert "[hoist]: unknown section" in load_error(tmp_path, mapping)


def test_unknown_key_is_named(tmp_path):
    mapping = sample_mapping()
    mapping["boom"]["lenght_m"] = 22.0
    assert "machine.toml: [boom] lenght_m: unknown key (got 22.0)" in load_error(tmp_path, mapping)


def test_missing_section_is_named(tmp_path):
    mapping = sample_mapping()
    del mapping["cable"]
    assert "[cable]: missing section" in load_error(tmp_path, mapping)


def test_section_that_is_not_a_table(tmp_path):
    mapping = sample_mapping()
    mapping["grab"] = 3
    assert "[grab]: must be a table (got 3)" in load_error(tmp_path, mapping)


REQUIRED = [(s, k) for s, keys in sample_mapping().items() for k in keys
            if (s, k) not in OPTIONAL_DEFAULTS and (s, k) != ("boom", "com_from_pivot_m")]


@pytest.mark.parametrize("section,key", REQUIRED, ids=lambda x: str(x))
def test_missing_required_key_is_named(tmp_path, section, key):
    mapping = sample_mapping()
    del mapping[section][key]
    assert f"[{section}] {key}: missing required key" in load_error(tmp_path, mapping)


def test_all_problems_of_a_file_are_reported_together(tmp_path):
    mapping = sample_mapping()
    mapping["grab"]["mass_kg"] = -1.0
    mapping["cable"]["ropes"] = 2.5
    mapping["boom"]["typo"] = 1
    with pytest.raises(DatasheetError) as info:
        load_datasheet(write(tmp_path, mapping))
    assert len(info.value.problems) == 3
    assert all(p.startswith(str(tmp_path / "machine.toml") + ": [") for p in info.value.problems)


def test_invalid_toml_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[boom\nlength_m = 1\n", encoding="utf-8")
    with pytest.raises(DatasheetError, match=r"broken\.toml: invalid TOML"):
        load_datasheet(path)


# --- errors: values ---------------------------------------------------------

def test_message_format_is_file_section_key_problem_value(tmp_path):
    message = load_error(tmp_path, with_key("grab", "mass_kg", -1.0))
    assert message == f"{tmp_path / 'machine.toml'}: [grab] mass_kg: must be positive (got -1.0)"


def test_string_for_a_number(tmp_path):
    assert "[boom] mass_kg: must be a number (got '14000')" in load_error(tmp_path, with_key("boom", "mass_kg", "14000"))


def test_bool_is_not_a_number(tmp_path):
    assert "[grab] inertia_scale: must be a number (got True)" in load_error(tmp_path, with_key("grab", "inertia_scale", True))


def test_bool_is_not_an_integer(tmp_path):
    assert "[cable] ropes: must be an integer (got True)" in load_error(tmp_path, with_key("cable", "ropes", True))


@pytest.mark.parametrize("section,key", [("cable", "ropes"), ("slew_drive", "motors"), ("luff_drive", "cylinders")])
def test_float_for_an_integer_key(tmp_path, section, key):
    message = load_error(tmp_path, with_key(section, key, 2.0))
    assert f"[{section}] {key}: must be an integer" in message and "(got 2.0)" in message


@pytest.mark.parametrize("section,key", [("cable", "ropes"), ("slew_drive", "motors"), ("luff_drive", "cylinders")])
def test_integer_key_must_be_at_least_one(tmp_path, section, key):
    assert f"[{section}] {key}: must be an integer >= 1 (got 0)" in load_error(tmp_path, with_key(section, key, 0))


def test_name_must_be_a_string(tmp_path):
    assert "[machine] name: must be a string (got 7)" in load_error(tmp_path, with_key("machine", "name", 7))


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_non_finite_value(tmp_path, value):
    message = load_error(tmp_path, with_key("luff_drive", "base_x_m", value))
    assert "[luff_drive] base_x_m: must be finite" in message


@pytest.mark.parametrize("value", [0.0, -3.0])
@pytest.mark.parametrize("section,key", [("boom", "length_m"), ("machine", "gravity_m_s2"),
                                         ("slew_drive", "valve_time_constant_s"), ("grab", "inertia_scale")])
def test_must_be_positive(tmp_path, section, key, value):
    assert f"[{section}] {key}: must be positive (got {value!r})" in load_error(tmp_path, with_key(section, key, value))


@pytest.mark.parametrize("section,key", [("upper_carriage", "slew_friction_nm"),
                                         ("upper_carriage", "slew_damping_nm_s"),
                                         ("slew_drive", "leakage_m3_s_pa"),
                                         ("slew_drive", "tank_pressure_pa"),
                                         ("luff_drive", "tank_pressure_pa")])
def test_non_negative_keys_refuse_negative(tmp_path, section, key):
    assert f"[{section}] {key}: must be >= 0 (got -1.0)" in load_error(tmp_path, with_key(section, key, -1.0))


@pytest.mark.parametrize("value", [0.0, 1.01])
def test_mech_efficiency_range(tmp_path, value):
    assert f"[slew_drive] mech_efficiency: must satisfy 0 < x <= 1 (got {value!r})" in load_error(
        tmp_path, with_key("slew_drive", "mech_efficiency", value))


# --- errors: cross-field checks --------------------------------------------

def test_luff_min_must_be_below_luff_max(tmp_path):
    message = load_error(tmp_path, with_key("boom", "luff_min_deg", 80.0))
    assert "[boom] luff_min_deg: must be less than luff_max_deg = 80.0 (got 80.0)" in message


def test_luff_max_must_be_below_vertical(tmp_path):
    assert "[boom] luff_max_deg: must be less than 90 (got 90.0)" in load_error(tmp_path, with_key("boom", "luff_max_deg", 90.0))


def test_boom_centre_of_mass_on_the_boom(tmp_path):
    assert "[boom] com_from_pivot_m: must not exceed length_m" in load_error(tmp_path, with_key("boom", "com_from_pivot_m", 18.3))


def test_cable_length_min_below_max(tmp_path):
    message = load_error(tmp_path, with_key("cable", "length_min_m", 100.0))
    assert "[cable] length_min_m: must be less than length_max_m = 100.0 (got 100.0)" in message


def test_grab_centre_of_mass_inside_the_grab(tmp_path):
    assert "[grab] com_below_attachment_m: must not exceed height_m" in load_error(
        tmp_path, with_key("grab", "com_below_attachment_m", 7.7))


def test_rod_thinner_than_piston(tmp_path):
    message = load_error(tmp_path, with_key("luff_drive", "rod_diameter_m", 0.221))
    assert "[luff_drive] rod_diameter_m: must be less than piston_diameter_m = 0.221 (got 0.221)" in message


def test_rod_pin_on_the_boom(tmp_path):
    assert "[luff_drive] boom_attach_m: must not exceed [boom] length_m" in load_error(
        tmp_path, with_key("luff_drive", "boom_attach_m", 18.3))


@pytest.mark.parametrize("drive", ["slew_drive", "luff_drive"])
def test_tank_below_supply(tmp_path, drive):
    message = load_error(tmp_path, with_key(drive, "tank_pressure_pa", 26.0e6))
    assert f"[{drive}] tank_pressure_pa: must be less than supply_pressure_pa" in message


@pytest.mark.parametrize("drive", ["slew_drive", "luff_drive"])
def test_supply_not_above_relief(tmp_path, drive):
    message = load_error(tmp_path, with_key(drive, "supply_pressure_pa", 28.1e6))
    assert f"[{drive}] supply_pressure_pa: must not exceed relief_pressure_pa = 28000000.0 (got 28100000.0)" in message


def test_supply_equal_to_relief_is_allowed(tmp_path):
    ds = load_datasheet(write(tmp_path, with_key("slew_drive", "supply_pressure_pa", 28.0e6)))
    assert ds.slew_drive.supply_pressure_pa == ds.slew_drive.relief_pressure_pa


def test_mast_cylinder_must_lengthen_as_the_boom_rises(tmp_path):
    # Base pin above the pivot line: with base (0.81, 3.0) and luff 48 deg,
    # d(L^2)/d(luff) = 2a (0.81 sin 48 - 3.0 cos 48) = 2a (0.602 - 2.007) < 0,
    # so extending the cylinder would lower the boom.
    message = load_error(tmp_path, with_key("luff_drive", "base_z_m", 3.0))
    assert "[luff_drive] base_z_m:" in message and "luff_min_deg = 48.0" in message


def test_mast_cylinder_check_matches_the_geometry():
    # The check must agree with the cylinder length of the spec computed
    # directly: L(luff) = |a (cos, sin) - (bx, bz)| grows over the range.
    ds = load_datasheet(SAMPLE)
    a, bx, bz = ds.luff_drive.boom_attach_m, ds.luff_drive.base_x_m, ds.luff_drive.base_z_m
    angles = [math.radians(ds.boom.luff_min_deg + i * 0.5) for i in range(65)]
    lengths = [math.hypot(a * math.cos(t) - bx, a * math.sin(t) - bz) for t in angles]
    assert all(l2 > l1 for l1, l2 in zip(lengths, lengths[1:]))


def test_cross_checks_also_in_parse_datasheet():
    mapping = sample_mapping()
    mapping["cable"]["length_max_m"] = 0.5
    with pytest.raises(DatasheetError, match=r"^calib: \[cable\] length_min_m: must be less than length_max_m"):
        parse_datasheet(mapping, source="calib")


# --- with_values errors -----------------------------------------------------

def test_with_values_revalidates_and_names_the_key():
    ds = load_datasheet(SAMPLE)
    with pytest.raises(DatasheetError, match=r"\[grab\] mass_kg: must be positive \(got -5\.0\)"):
        with_values(ds, {"grab.mass_kg": -5.0})
    with pytest.raises(DatasheetError, match=r"\[cable\] ropes: must be an integer"):
        with_values(ds, {"cable.ropes": 2.0})


def test_with_values_revalidates_cross_fields():
    ds = load_datasheet(SAMPLE)
    with pytest.raises(DatasheetError, match=r"\[luff_drive\] rod_diameter_m: must be less than piston_diameter_m"):
        with_values(ds, {"luff_drive.piston_diameter_m": 0.1})


@pytest.mark.parametrize("dotted,expected", [
    ("grab.mas_kg", r"\[grab\] mas_kg: unknown key 'grab\.mas_kg'"),
    ("hoist.speed_m_s", r"\[hoist\] speed_m_s: unknown section in 'hoist\.speed_m_s'"),
    ("mass_kg", r"'mass_kg': key must be written 'section\.key'"),
])
def test_with_values_unknown_key_is_named(dotted, expected):
    ds = load_datasheet(SAMPLE)
    with pytest.raises(DatasheetError, match=expected):
        with_values(ds, {dotted: 1.0})


# --- plausibility bounds (docs/spec/datasheet.md, "Plausibility bounds (grabtwin)") ---

from grabtwin.io.datasheet import PLAUSIBLE_BOUNDS  # noqa: E402

SPEC = Path(__file__).resolve().parents[1] / "docs" / "spec" / "datasheet.md"
EXAMPLE = Path(__file__).resolve().parent / "fixtures" / "example-machine.toml"
BOUNDED = [(s, k) for s, keys in PLAUSIBLE_BOUNDS.items() for k in keys]


def spec_bounds() -> dict[str, tuple[float, float, str]]:
    text = SPEC.read_text(encoding="utf-8")
    section = text.split("## Plausibility bounds (grabtwin)", 1)[1]
    rows = {}
    for line in section.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0].strip("`")] = (float(cells[1]), float(cells[2]), cells[3])
    return rows


def test_every_key_has_bounds_and_the_spec_states_the_same():
    raw = sample_mapping()
    # every key, in datasheet order (grabtwin's own at the end of their section)
    assert BOUNDED == [(s, k) for s in raw for k in [*raw[s], *(k for t, k in sorted(GRABTWIN_KEYS) if t == s)]]
    stated = spec_bounds()
    assert list(stated) == [f"{s}.{k}" for s, k in BOUNDED]
    for section, key in BOUNDED:
        low, high, unit = PLAUSIBLE_BOUNDS[section][key]
        assert stated[f"{section}.{key}"] == (low, high, unit or "1"), (section, key)
        assert low < high < 2**53  # an integer within the bounds converts to float exactly


def test_spec_copy_only_extends_the_shared_contract():
    # The shared contract (shared/spec/) lies beside the checkout where there is one.
    shared = Path(__file__).resolve().parents[2] / "shared" / "spec" / "datasheet.md"
    ours = SPEC.read_text(encoding="utf-8")
    # grabtwin's own sections, each headed "... (grabtwin)", follow the contract.
    contract = re.split(r"\n## [^\n]*\(grabtwin\)\n", ours, maxsplit=1)[0]
    if shared.is_file():
        assert contract == shared.read_text(encoding="utf-8")
    assert "## Sections and keys" in contract


@pytest.mark.parametrize("path", SAMPLES + [EXAMPLE], ids=lambda p: p.name)
def test_samples_and_the_spec_example_lie_within_the_bounds(path):
    ds = load_datasheet(path)
    for dotted, value in flat_values(ds).items():
        section, key = dotted.split(".")
        low, high, _ = PLAUSIBLE_BOUNDS[section][key]
        assert low <= (len(value) if isinstance(value, str) else value) <= high, dotted


def _too_high(section: str, key: str):
    low, high, _ = PLAUSIBLE_BOUNDS[section][key]
    if section == "machine" and key == "name":
        return "x" * (int(high) + 1)
    if key in ("ropes", "motors", "cylinders") or isinstance(sample_mapping()[section].get(key), int):
        return int(high) + 1
    return high * 10.0


# mech_efficiency's upper bound is the spec's own rule (x <= 1), which speaks first.
@pytest.mark.parametrize("section,key", [b for b in BOUNDED if b != ("slew_drive", "mech_efficiency")],
                         ids=lambda x: str(x))
def test_value_above_its_bound_is_refused_naming_file_key_and_bound(tmp_path, section, key):
    low, high, unit = PLAUSIBLE_BOUNDS[section][key]
    message = load_error(tmp_path, with_key(section, key, _too_high(section, key)))
    assert message.startswith(f"{tmp_path / 'machine.toml'}: [{section}] {key}: must be at most {high:g}")
    assert f"plausibility bounds {low:g} ... {high:g}" in message
    assert len(message.splitlines()) == 1


BOUNDED_BELOW = [(s, k) for s, k in BOUNDED if PLAUSIBLE_BOUNDS[s][k][0] > 1 or
                 (PLAUSIBLE_BOUNDS[s][k][0] != 0 and (s, k) not in
                  {("cable", "ropes"), ("slew_drive", "motors"), ("luff_drive", "cylinders")})]


@pytest.mark.parametrize("section,key", BOUNDED_BELOW, ids=lambda x: str(x))
def test_value_below_its_bound_is_refused(tmp_path, section, key):
    low, high, _ = PLAUSIBLE_BOUNDS[section][key]
    value = low * 10.0 if low < 0 else low / 10.0
    message = load_error(tmp_path, with_key(section, key, value))
    assert f"[{section}] {key}: must be at least {low:g}" in message and f"(got {value!r})" in message


@pytest.mark.parametrize("section,key", [(s, k) for s, k in BOUNDED if s != "machine" or k != "name"],
                         ids=lambda x: str(x))
def test_values_at_the_bounds_are_accepted_unless_a_cross_check_says_otherwise(section, key):
    # Each end of each bound on its own, the other values the sample's: the
    # datasheet then fails, if at all, only by a cross-field rule, never by
    # the bound itself.
    ds = load_datasheet(SAMPLE)
    low, high, _ = PLAUSIBLE_BOUNDS[section][key]
    for end in (low, high):
        value = int(end) if key in ("ropes", "motors", "cylinders") else float(end)
        try:
            new = with_values(ds, {f"{section}.{key}": value})
        except DatasheetError as exc:
            assert "plausibility" not in str(exc), str(exc)
        else:
            assert getattr(getattr(new, section), key) == value


def _toml_with(path: Path, section: str, key: str, literal: str) -> str:
    """The sample's TOML text with one value replaced by a literal as written."""
    lines = path.read_text(encoding="utf-8").splitlines()
    current = None
    for i, line in enumerate(lines):
        if line.startswith("["):
            current = line.strip("[] ")
        elif current == section and line.split("=")[0].strip() == key:
            lines[i] = f"{key} = {literal}"
            return "\n".join(lines) + "\n"
    raise AssertionError((section, key))


@pytest.mark.parametrize("section,key,literal,expected", [
    # The reported cases: each was accepted, or a traceback, before.
    ("grab", "mass_kg", "1" + "0" * 309, r"\[grab\] mass_kg: must be at most 100000 kg .*\(got an integer of 310 digits\)"),
    ("cable", "ropes", "1" + "0" * 309, r"\[cable\] ropes: must be at most 16 ropes .*\(got an integer of 310 digits\)"),
    ("grab", "height_m", "1e200", r"\[grab\] height_m: must be at most 30 m .*\(got 1e\+200\)"),
    ("boom", "mass_kg", "1e308", r"\[boom\] mass_kg: must be at most 200000 kg .*\(got 1e\+308\)"),
    ("cable", "length_max_m", "1e9", r"\[cable\] length_max_m: must be at most 500 m .*\(got 1000000000\.0\)"),
    ("luff_drive", "base_x_m", "-" + "9" * 400, r"\[luff_drive\] base_x_m: must be at least -10 m .*\(got a negative integer of 400 digits\)"),
])
def test_absurd_values_are_refused_on_load(tmp_path, section, key, literal, expected):
    path = tmp_path / "absurd.toml"
    path.write_text(_toml_with(SAMPLE, section, key, literal), encoding="utf-8")
    with pytest.raises(DatasheetError, match=r"^" + str(path).replace(".", r"\.") + ": " + expected) as info:
        load_datasheet(path)
    assert len(info.value.problems) == 1


def test_integer_in_a_float_key_within_bounds_is_converted_exactly(tmp_path):
    text = _toml_with(SAMPLE, "slew_drive", "supply_pressure_pa", "26000000")
    path = tmp_path / "int.toml"
    path.write_text(text.replace("mass_kg = 11500.0", "mass_kg = 11_500"), encoding="utf-8")
    ds = load_datasheet(path)
    assert ds.slew_drive.supply_pressure_pa == 26e6 and type(ds.slew_drive.supply_pressure_pa) is float
    assert ds.grab.mass_kg == 11500.0 and type(ds.grab.mass_kg) is float


def test_integer_beyond_pythons_digit_limit_is_invalid_toml(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text(_toml_with(SAMPLE, "grab", "mass_kg", "9" * 5000), encoding="utf-8")
    with pytest.raises(DatasheetError, match=r"huge\.toml: invalid TOML \(Exceeds the limit"):
        load_datasheet(path)


def test_deeply_nested_toml_is_invalid_toml_not_a_recursion_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n", encoding="utf-8")
    with pytest.raises(DatasheetError, match=r"deep\.toml: invalid TOML \(arrays or tables nested too deeply\)"):
        load_datasheet(path)


@pytest.mark.parametrize("name,problem", [("GB\n80", "must be a single line of printable text"),
                                          ("x" * 201, "must be at most 200 characters")])
def test_name_is_one_line_of_bounded_length(tmp_path, name, problem):
    assert f"[machine] name: {problem}" in load_error(tmp_path, with_key("machine", "name", name))


def test_with_values_checks_the_bounds_too():
    ds = load_datasheet(SAMPLE)
    with pytest.raises(DatasheetError, match=r"\[cable\] length_max_m: must be at most 500 m"):
        with_values(ds, {"cable.length_max_m": 1e9})
    with pytest.raises(DatasheetError, match=r"\[grab\] mass_kg: must be at most .*an integer of about 5000 digits"):
        with_values(ds, {"grab.mass_kg": 10**4999})


def test_cli_refuses_an_absurd_datasheet_with_one_line(tmp_path, capsys):
    from grabtwin.cli import main

    path = tmp_path / "absurd.toml"
    path.write_text(_toml_with(SAMPLE, "cable", "length_max_m", "1e9"), encoding="utf-8")
    log = SAMPLE.with_suffix(".csv")
    assert main(["simulate", str(path), str(log), "--out", str(tmp_path / "sim.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{path}: [cable] length_max_m: must be at most 500 m" in err
    assert not (tmp_path / "sim.csv").exists()
