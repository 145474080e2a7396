"""Mapping files: parsing, unit conversion factors, and errors that name file, table and key."""

import math
import textwrap
from pathlib import Path

import pytest

from grabtwin.fmu_bridge import FmuMappingError, builtin_mapping_path, load_mapping
from grabtwin.fmu_bridge.units import UNITS, lookup_unit

BASE = """
[fmu]
path = "supplier.fmu"

[inputs]
valve = { variable = "u_valve", unit = "%" }
rate = { variable = "w", unit = "deg/s" }

[outputs]
effort = { variable = "T_out", unit = "kN.m" }

[outputs.pressures]
p_slew_a = { variable = "pA", unit = "bar" }
p_slew_b = { variable = "pB", unit = "MPa" }

[parameters]
Disp = { key = "slew_drive.motor_displacement_m3", scale = 1e6 }
p_sup = { key = "slew_drive.supply_pressure_pa", unit = "bar" }
pA0 = { twin = "p_slew_a", unit = "bar" }
n_poles = 4
k = { value = 2.5 }
"""


def write(tmp_path: Path, text: str, name: str = "map.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def test_unit_table_extends_the_log_units_with_efforts():
    # Every machine-log unit is there with the log's factor, plus N, kN, N.m, kN.m.
    assert lookup_unit("bar").to_si == 1e5 and lookup_unit("bar").quantity == "pressure"
    assert lookup_unit("%").to_si == 1e-2
    assert lookup_unit("deg/s").to_si == pytest.approx(math.pi / 180, rel=1e-15)
    assert lookup_unit("kN.m").quantity == "torque" and lookup_unit("kN.m").to_si == 1e3
    assert lookup_unit("kN").quantity == "force"
    assert {"Pa", "kPa", "MPa", "bar", "rad", "deg", "rad/s", "deg/s", "m", "mm", "m/s", "mm/s",
            "1", "%", "N", "kN", "N.m", "kN.m"} <= set(UNITS)
    with pytest.raises(KeyError, match="psi"):
        lookup_unit("psi")


def test_parse_full_mapping(tmp_path):
    m = load_mapping(write(tmp_path, BASE))
    assert m.fmu_path == (tmp_path / "supplier.fmu").resolve()
    assert m.builtin is None
    assert m.joint == "rotational"
    assert m.input_signals == ("rate", "valve")  # fixed order position, rate, valve
    valve = m.inputs[1]
    # 0.5 (SI command) is 50 % for the FMU
    assert 0.5 * valve.fmu_per_si == pytest.approx(50.0, rel=1e-15)
    rate = m.inputs[0]
    assert math.pi * rate.fmu_per_si == pytest.approx(180.0, rel=1e-15)
    assert 2.0 * m.effort.si_per_fmu == 2000.0  # 2 kN.m -> 2000 N.m
    assert [(p.signal, p.variable) for p in m.pressures] == [("p_slew_a", "pA"), ("p_slew_b", "pB")]
    assert 3.0 * m.pressures[1].si_per_fmu == 3e6
    params = {p.variable: p for p in m.parameters}
    assert params["Disp"].source == "datasheet" and params["Disp"].factor == 1e6
    assert params["p_sup"].factor == pytest.approx(1e-5, rel=1e-15)
    assert params["pA0"].source == "twin" and params["pA0"].name == "p_slew_a"
    assert params["n_poles"].source == "literal" and params["n_poles"].literal == 4
    assert params["k"].literal == 2.5
    assert m.datasheet_keys == ("slew_drive.motor_displacement_m3", "slew_drive.supply_pressure_pa")
    assert m.twin_names == ("p_slew_a",)


def test_linear_actuator_and_sign(tmp_path):
    m = load_mapping(write(tmp_path, """
        [fmu]
        builtin = "luff_drive"
        [inputs]
        position = { variable = "x", unit = "mm" }
        rate = { variable = "v", unit = "mm/s", sign = -1 }
        [outputs]
        effort = { variable = "F", unit = "kN", sign = -1 }
    """))
    assert m.joint == "linear" and m.builtin == "luff_drive" and m.fmu_path is None
    assert m.inputs[1].fmu_per_si == pytest.approx(-1e3, rel=1e-15)
    assert m.effort.si_per_fmu == -1e3


def test_degree_datasheet_key_is_converted_to_rad_unless_unit_deg(tmp_path):
    m = load_mapping(write(tmp_path, BASE + """
        lo = { key = "boom.luff_min_deg" }
        lo_deg = { key = "boom.luff_min_deg", unit = "deg" }
    """.replace("        ", "")))
    params = {p.variable: p for p in m.parameters}
    assert 90.0 * params["lo"].factor == pytest.approx(math.pi / 2, rel=1e-15)
    assert params["lo_deg"].factor == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        ('unit = "%"', 'unit = "percent"', ["[inputs] valve.unit", "unknown unit 'percent'"]),
        ('unit = "deg/s"', 'unit = "deg"', ["[inputs] rate", "angle", "angular rate"]),
        ('unit = "kN.m"', 'unit = "bar"', ["[outputs] effort", "torque or a force"]),
        ('unit = "kN.m"', 'unit = "kN"', ["[inputs] rate", "linear", "speed"]),
        ('p_slew_b = {', 'p_slew_B = {', ["[outputs.pressures]", "'p_slew_B'", "p_slew_b"]),
        ('unit = "MPa"', 'unit = "mm"', ["[outputs.pressures] p_slew_b", "not a pressure"]),
        ('valve = {', 'valv = {', ["[inputs]", "'valv'"]),
        ('path = "supplier.fmu"', 'path = "a.fmu"\nbuiltin = "slew_drive"', ["[fmu]", "exactly one"]),
        ('scale = 1e6', 'scale = 0', ["[parameters] Disp.scale", "non-zero"]),
        ('key = "slew_drive.motor_displacement_m3"', 'key = "motor_displacement_m3"', ["[parameters] Disp.key", "section.key"]),
        ('k = { value = 2.5 }', 'k = { value = 2.5, unit = "bar" }', ["[parameters] k", "literal"]),
        ('k = { value = 2.5 }', 'k = true', ["[parameters] k", "must be a number"]),
        ('k = { value = 2.5 }', 'k = { key = "a.b", twin = "x" }', ["[parameters] k", "exactly one"]),
        ('k = { value = 2.5 }', 'a.b = 3', ["[parameters] a", "must be quoted"]),
        ('k = { value = 2.5 }', 'u_valve = 3', ["[parameters] u_valve", "already mapped by [inputs] valve"]),
        ('rate = { variable = "w", unit = "deg/s" }', 'rate = { variable = "w", unit = "deg/s", sign = 2 }',
         ["[inputs] rate.sign", "1 or -1"]),
        ('[outputs]\neffort = { variable = "T_out", unit = "kN.m" }', '[outputs]', ["[outputs]", "'effort'"]),
    ],
)
def test_errors_name_file_table_and_key(tmp_path, old, new, fragments):
    assert old in BASE
    path = write(tmp_path, BASE.replace(old, new, 1))
    with pytest.raises(FmuMappingError) as info:
        load_mapping(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message


def test_missing_table_and_bad_toml(tmp_path):
    path = write(tmp_path, "[fmu]\npath = 'x.fmu'\n[inputs]\nvalve = { variable = 'u', unit = '1' }\n")
    with pytest.raises(FmuMappingError, match=r"map\.toml: \[outputs\]: missing table"):
        load_mapping(path)
    path = write(tmp_path, "[fmu\n", name="broken.toml")
    with pytest.raises(FmuMappingError, match=r"broken\.toml: not valid TOML"):
        load_mapping(path)
    with pytest.raises(FmuMappingError, match="cannot read"):
        load_mapping(tmp_path / "absent.toml")


@pytest.mark.parametrize("name, joint, inputs", [
    ("slew_drive", "rotational", ("rate", "valve")),
    ("luff_drive", "linear", ("position", "rate", "valve")),
])
def test_our_own_mappings_parse(name, joint, inputs):
    m = load_mapping(builtin_mapping_path(name))
    assert m.builtin == name and m.joint == joint and m.input_signals == inputs
    # Every input and output of ours is already SI.
    assert all(s.fmu_per_si == 1.0 for s in m.inputs + m.pressures + (m.effort,))
    assert all(p.factor == 1.0 for p in m.parameters)
