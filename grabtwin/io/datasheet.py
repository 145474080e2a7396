"""Machine datasheet (TOML) reader and writer, contract: spec/datasheet.md.

Rules enforced (each violation is a DatasheetError whose lines read
"<file>: [section] key: problem (got <value>)"; all per-key problems of a
file are reported together, one per line):

- only the listed sections and keys; an unknown one is an error naming it;
- every key not marked optional is required; optional keys get the spec
  defaults (gravity_m_s2 9.81, slew_friction_nm 0, slew_damping_nm_s 0,
  com_from_pivot_m length_m / 2, mech_efficiency 1, leakage_m3_s_pa 0,
  tank_pressure_pa 0, valve_time_constant_s 0.05, inertia_scale 1), except
  lateral_stiffness_n_m, whose absence means a rigid boom (None), and
  slew_friction_stiffness_nm_rad, whose absence means a ring that slides at
  any rate (None);
- numbers are TOML integers or floats (a bool or a string is not a number),
  the integer keys (ropes, motors, cylinders) must be TOML integers >= 1;
- every number is finite and positive, except: slew_friction_nm,
  slew_damping_nm_s, leakage_m3_s_pa and tank_pressure_pa may be 0,
  base_x_m and base_z_m may have any sign, 0 < mech_efficiency <= 1;
- every value lies within its plausibility bounds (PLAUSIBLE_BOUNDS below,
  stated in spec/datasheet.md, "Plausibility bounds (grabtwin)"): a value no
  real DWHG has is a typo or a unit slip, and refused before it reaches the
  model (a 1e9 m rope would be 80 million segments, a 1e308 kg boom an `inf`
  in the URDF). A TOML integer in a float key is compared with the bounds as
  the exact integer, then converted (exactly: every bound is below 2**53), so
  an integer of any size is an error, never an OverflowError;
- the name is a single line of at most 200 characters.

Cross-field checks, added because the models are meaningless without them
(checked once every key is valid on its own):

- luff_min_deg < luff_max_deg < 90 (the boom is elevated, never past vertical);
- slew_friction_stiffness_nm_rad only with slew_friction_nm > 0 (a ring
  without friction has nothing to stick with);
- com_from_pivot_m <= length_m and boom_attach_m <= length_m (both lie on the
  boom);
- length_min_m < length_max_m;
- com_below_attachment_m <= height_m (the centre of mass is inside the grab);
- rod_diameter_m < piston_diameter_m (the rod chamber has an area);
- tank_pressure_pa < supply_pressure_pa <= relief_pressure_pa for each drive;
- the mast cylinder length grows with the luff angle over the whole range
  [luff_min_deg, luff_max_deg], so that extending the cylinders raises the boom
  and the stroke (0 at luff_min) is a one-to-one function of the luff angle.

Values are kept in the datasheet's own units (angles in degrees, as the keys
say). Build a Datasheet through load_datasheet, parse_datasheet or
with_values: the dataclasses themselves do not validate.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import tomli_w


class DatasheetError(ValueError):
    """A datasheet breaks the contract; `problems` holds one line per problem."""

    def __init__(self, problems: list[str] | tuple[str, ...] | str):
        self.problems: tuple[str, ...] = (problems,) if isinstance(problems, str) else tuple(problems)
        super().__init__("\n".join(self.problems))


@dataclass(frozen=True)
class MachineInfo:
    name: str
    gravity_m_s2: float


@dataclass(frozen=True)
class UpperCarriage:
    slew_inertia_kg_m2: float
    slew_friction_nm: float
    slew_damping_nm_s: float
    # The slew ring's pre-sliding stiffness (Dahl): the torque per radian
    # it resists with before it slides; None: it slides at any rate (the key
    # left out).
    slew_friction_stiffness_nm_rad: float | None = None


@dataclass(frozen=True)
class Boom:
    length_m: float
    mass_kg: float
    com_from_pivot_m: float
    pivot_radius_m: float
    pivot_height_m: float
    luff_min_deg: float
    luff_max_deg: float
    # Sideways force at the tip per metre of sideways tip deflection; None:
    # rigid (the key left out).
    lateral_stiffness_n_m: float | None = None


@dataclass(frozen=True)
class Cable:
    ropes: int
    diameter_m: float
    linear_density_kg_m: float
    axial_stiffness_n: float
    length_min_m: float
    length_max_m: float


@dataclass(frozen=True)
class Grab:
    mass_kg: float
    height_m: float
    width_m: float
    thickness_m: float
    com_below_attachment_m: float
    inertia_scale: float


@dataclass(frozen=True)
class SlewDrive:
    motors: int
    motor_displacement_m3: float
    gear_ratio: float
    mech_efficiency: float
    line_volume_m3: float
    bulk_modulus_pa: float
    leakage_m3_s_pa: float
    supply_pressure_pa: float
    tank_pressure_pa: float
    relief_pressure_pa: float
    valve_rated_flow_m3_s: float
    valve_rated_dp_pa: float
    valve_time_constant_s: float


@dataclass(frozen=True)
class LuffDrive:
    cylinders: int
    piston_diameter_m: float
    rod_diameter_m: float
    base_x_m: float
    base_z_m: float
    boom_attach_m: float
    line_volume_m3: float
    bulk_modulus_pa: float
    supply_pressure_pa: float
    tank_pressure_pa: float
    relief_pressure_pa: float
    valve_rated_flow_m3_s: float
    valve_rated_dp_pa: float
    valve_time_constant_s: float


@dataclass(frozen=True)
class Datasheet:
    machine: MachineInfo
    upper_carriage: UpperCarriage
    boom: Boom
    cable: Cable
    grab: Grab
    slew_drive: SlewDrive
    luff_drive: LuffDrive
    # Where the values came from; not part of equality, so a datasheet saved
    # and loaded back compares equal to the original.
    source: str = field(default="<datasheet>", compare=False)


# ---------------------------------------------------------------------------
# Schema: the spec's table as data. kind: "str", "float", "int";
# rule: "positive", "nonneg", "any" (finite, any sign), "efficiency" (0 < x <= 1),
# "count" (integer >= 1); default: None (required), a value, or a callable of
# the section's already-parsed values.

@dataclass(frozen=True)
class _Key:
    kind: str
    rule: str
    default: Any = None


def _pos(default: Any = None) -> _Key:
    return _Key("float", "positive", default)


def _absent(section: Mapping[str, Any]) -> None:
    """An optional key whose absence means something (a rigid boom), not a number."""
    return None


def _half_length(section: Mapping[str, Any]) -> float | None:
    length = section.get("length_m")
    return None if length is None else length / 2.0


_SCHEMA: dict[str, tuple[type, dict[str, _Key]]] = {
    "machine": (MachineInfo, {
        "name": _Key("str", "any"),
        "gravity_m_s2": _pos(9.81),
    }),
    "upper_carriage": (UpperCarriage, {
        "slew_inertia_kg_m2": _pos(),
        "slew_friction_nm": _Key("float", "nonneg", 0.0),
        "slew_damping_nm_s": _Key("float", "nonneg", 0.0),
        "slew_friction_stiffness_nm_rad": _pos(_absent),
    }),
    "boom": (Boom, {
        "length_m": _pos(),
        "mass_kg": _pos(),
        "com_from_pivot_m": _pos(_half_length),
        "pivot_radius_m": _pos(),
        "pivot_height_m": _pos(),
        "luff_min_deg": _pos(),
        "luff_max_deg": _pos(),
        "lateral_stiffness_n_m": _pos(_absent),
    }),
    "cable": (Cable, {
        "ropes": _Key("int", "count"),
        "diameter_m": _pos(),
        "linear_density_kg_m": _pos(),
        "axial_stiffness_n": _pos(),
        "length_min_m": _pos(),
        "length_max_m": _pos(),
    }),
    "grab": (Grab, {
        "mass_kg": _pos(),
        "height_m": _pos(),
        "width_m": _pos(),
        "thickness_m": _pos(),
        "com_below_attachment_m": _pos(),
        "inertia_scale": _pos(1.0),
    }),
    "slew_drive": (SlewDrive, {
        "motors": _Key("int", "count"),
        "motor_displacement_m3": _pos(),
        "gear_ratio": _pos(),
        "mech_efficiency": _Key("float", "efficiency", 1.0),
        "line_volume_m3": _pos(),
        "bulk_modulus_pa": _pos(),
        "leakage_m3_s_pa": _Key("float", "nonneg", 0.0),
        "supply_pressure_pa": _pos(),
        "tank_pressure_pa": _Key("float", "nonneg", 0.0),
        "relief_pressure_pa": _pos(),
        "valve_rated_flow_m3_s": _pos(),
        "valve_rated_dp_pa": _pos(),
        "valve_time_constant_s": _pos(0.05),
    }),
    "luff_drive": (LuffDrive, {
        "cylinders": _Key("int", "count"),
        "piston_diameter_m": _pos(),
        "rod_diameter_m": _pos(),
        "base_x_m": _Key("float", "any"),
        "base_z_m": _Key("float", "any"),
        "boom_attach_m": _pos(),
        "line_volume_m3": _pos(),
        "bulk_modulus_pa": _pos(),
        "supply_pressure_pa": _pos(),
        "tank_pressure_pa": _Key("float", "nonneg", 0.0),
        "relief_pressure_pa": _pos(),
        "valve_rated_flow_m3_s": _pos(),
        "valve_rated_dp_pa": _pos(),
        "valve_time_constant_s": _pos(0.05),
    }),
}

# ---------------------------------------------------------------------------
# Plausibility bounds: the one table of them (spec/datasheet.md, "Plausibility
# bounds (grabtwin)", states the same numbers; tests/test_io_datasheet.py holds
# the two together). (min, max, unit), both ends inclusive, checked after the
# spec's own sign rules, so "must be positive" still comes first. Generous on
# purpose: every real DWHG, from a 1 t trench grab on a small crawler to a
# 100 t grab on the largest bases, lies well inside; what lies outside is a
# typo or a unit slip (mm for m, bar for Pa, radians for degrees). Where the
# test rig or a calibration moves a value beyond the real machines, the bound
# says so. For [machine] name the bounds are its length in characters.

# The optional keys whose absence is their meaning (a rigid boom, a ring
# that slides): left out, the dataclass holds None.
ABSENT_MEANS_NONE: frozenset[tuple[str, str]] = frozenset(
    (section, key) for section, (_, keys) in _SCHEMA.items() for key, spec in keys.items() if spec.default is _absent)

PLAUSIBLE_BOUNDS: Mapping[str, Mapping[str, tuple[float, float, str]]] = MappingProxyType({
    "machine": MappingProxyType({
        "name": (0, 200, "characters"),              # free text, one line
        # Earth's surface gravity is 9.78 (equator) ... 9.83 (poles); the
        # margin takes any local value, and 0.981 or 98.1 is a slip.
        "gravity_m_s2": (9.0, 10.5, "m/s^2"),
    }),
    "upper_carriage": MappingProxyType({
        # Carriage + counterweight of 5 t ... 300 t at 1.5 ... 6 m radius of gyration.
        "slew_inertia_kg_m2": (1e4, 1e8, "kg.m^2"),
        # Slew drives deliver 1e4 ... 1e6 N.m at the ring; a ring friction 10x
        # the strongest drive could never be overcome.
        "slew_friction_nm": (0.0, 1e7, "N.m"),
        # 1e6 N.m (a strong slew drive's torque) at a crawl of 0.01 rad/s.
        "slew_damping_nm_s": (0.0, 1e8, "N.m.s"),
        # A ring that yields 1 rad before it slides under 1e4 N.m, up to one
        # that yields 1e-6 rad under 1e5 N.m.
        "slew_friction_stiffness_nm_rad": (1e4, 1e11, "N.m/rad"),
    }),
    "boom": MappingProxyType({
        "length_m": (2.0, 100.0, "m"),               # DWHG booms are 10 ... 40 m
        "mass_kg": (100.0, 2e5, "kg"),               # a 100 m lattice boom is ~100 t
        "com_from_pivot_m": (0.1, 100.0, "m"),       # and at most length_m (cross-check)
        "pivot_radius_m": (0.01, 10.0, "m"),
        "pivot_height_m": (0.1, 10.0, "m"),
        # Degrees by the key's name; 90 is the max so that "must be less than
        # 90" (the cross-check) says what is wrong with a vertical boom.
        "luff_min_deg": (0.1, 90.0, "deg"),
        "luff_max_deg": (0.1, 90.0, "deg"),
        # 3 EI / L^3 of a boom: a light 40 m lattice boom (EI ~ 1e8 N.m^2)
        # is ~5e3 N/m, a stiff 10 m box boom (EI ~ 1e10) ~3e7.
        "lateral_stiffness_n_m": (1e3, 1e9, "N/m"),
    }),
    "cable": MappingProxyType({
        "ropes": (1, 16, "ropes"),                   # a DWHG hangs its grab on 1 ... 4
        "diameter_m": (0.005, 0.2, "m"),             # wire ropes are 5 ... 100 mm
        # Steel wire rope is ~0.004 d^2 kg/m (d in mm): 0.1 kg/m at 5 mm,
        # 40 kg/m at 100 mm. The minimum is far lower because the validation
        # rig's point-like grab takes 1 % of a real rope's density.
        "linear_density_kg_m": (1e-3, 200.0, "kg/m"),
        # EA of a 5 mm rope is ~2e6 N, of a solid 0.2 m steel bar 7e9 N; the
        # maximum leaves room for stiffness sweeps (1000x a real rope, which
        # the replay then refuses for its time step, not the datasheet).
        "axial_stiffness_n": (1e5, 1e11, "N"),
        # Slurry trenches are up to ~250 m deep; the twin builds one rope
        # segment per 12.5 m, so 500 m is 40 segments, not 80 million.
        "length_min_m": (0.5, 500.0, "m"),
        "length_max_m": (0.5, 500.0, "m"),
    }),
    "grab": MappingProxyType({
        "mass_kg": (1e3, 1e5, "kg"),                 # 1 t trench grab ... 100 t
        "height_m": (0.5, 30.0, "m"),                # grab + guide frame, 3 ... 15 m
        "width_m": (0.2, 10.0, "m"),                 # panel length, 1.8 ... 4.2 m
        "thickness_m": (0.1, 10.0, "m"),             # wall thickness, 0.4 ... 2 m
        "com_below_attachment_m": (0.01, 30.0, "m"), # and at most height_m (cross-check)
        # All the mass in the box's corners gives 3x the solid-box inertia,
        # the physical maximum; the minimum is low because the validation
        # rig's point-like grab takes 1e-4 of a real grab's inertia.
        "inertia_scale": (1e-6, 10.0, ""),
    }),
    "slew_drive": MappingProxyType({
        "motors": (1, 16, "motors"),                 # slew drives have 1 ... 4
        "motor_displacement_m3": (1e-6, 1e-2, "m^3"),  # 1 cm^3 ... 10 l per revolution
        "gear_ratio": (1.0, 1e4, ""),                # direct-drive ~10, planetary ~200
        "mech_efficiency": (0.1, 1.0, ""),           # real drives 0.8 ... 0.97
        "line_volume_m3": (1e-5, 0.5, "m^3"),        # 10 cm^3 ... 500 l of oil per side
        # Mineral oil is 1.4 ... 2 GPa, down to ~0.1 GPa with hoses and air;
        # above 10 GPa is stiffer than any liquid.
        "bulk_modulus_pa": (1e7, 1e10, "Pa"),
        # 1e-9 leaks 30 l/s at 300 bar, more than any valve's rated flow.
        "leakage_m3_s_pa": (0.0, 1e-9, "m^3/(s.Pa)"),
        "supply_pressure_pa": (1e6, 1e8, "Pa"),      # 10 ... 1000 bar (real: 200 ... 450)
        # Below the supply pressure anyway (cross-check), so its maximum is
        # the supply's.
        "tank_pressure_pa": (0.0, 1e8, "Pa"),
        "relief_pressure_pa": (1e6, 1e8, "Pa"),
        "valve_rated_flow_m3_s": (1e-6, 0.1, "m^3/s"),  # 0.06 ... 6000 l/min
        "valve_rated_dp_pa": (1e4, 1e8, "Pa"),       # real: 5 ... 35 bar per edge
        "valve_time_constant_s": (1e-4, 10.0, "s"),  # real spools: 5 ... 200 ms
    }),
    "luff_drive": MappingProxyType({
        "cylinders": (1, 16, "cylinders"),           # mast cylinders: 1 ... 4
        "piston_diameter_m": (0.02, 1.0, "m"),
        "rod_diameter_m": (0.01, 1.0, "m"),          # and below the piston's (cross-check)
        "base_x_m": (-10.0, 10.0, "m"),              # the base pin lies on the carriage,
        "base_z_m": (-10.0, 10.0, "m"),              # within a few metres of the pivot
        "boom_attach_m": (0.1, 100.0, "m"),          # and at most length_m (cross-check)
        "line_volume_m3": (1e-5, 0.5, "m^3"),
        "bulk_modulus_pa": (1e7, 1e10, "Pa"),
        "supply_pressure_pa": (1e6, 1e8, "Pa"),
        "tank_pressure_pa": (0.0, 1e8, "Pa"),
        "relief_pressure_pa": (1e6, 1e8, "Pa"),
        "valve_rated_flow_m3_s": (1e-6, 0.1, "m^3/s"),
        "valve_rated_dp_pa": (1e4, 1e8, "Pa"),
        "valve_time_constant_s": (1e-4, 10.0, "s"),
    }),
})


def _shown(value: Any) -> str:
    """repr, except for an integer too long to print usefully (or at all:
    Python refuses to print one of more than 4300 digits)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**20:
        sign = "a negative" if value < 0 else "an"
        try:
            return f"{sign} integer of {len(str(abs(value)))} digits"
        except ValueError:  # beyond sys.get_int_max_str_digits()
            return f"{sign} integer of about {int(abs(value).bit_length() * math.log10(2)) + 1} digits"
    return repr(value)


def _problem(source: str, section: str, key: str | None, text: str, value: Any = dataclasses.MISSING) -> str:
    where = f"[{section}]" if key is None else f"[{section}] {key}"
    got = "" if value is dataclasses.MISSING else f" (got {_shown(value)})"
    return f"{source}: {where}: {text}{got}"


def _bound_problem(bounds: tuple[float, float, str], value: float | int) -> str | None:
    low, high, unit = bounds
    if low <= value <= high:
        return None
    unit = f" {unit}" if unit else ""
    side = f"at most {high:g}" if value > high else f"at least {low:g}"
    return f"must be {side}{unit} (plausibility bounds {low:g} ... {high:g}{unit})"


def _check_value(spec: _Key, value: Any, bounds: tuple[float, float, str]) -> tuple[Any, str | None]:
    """Return (normalised value, problem text or None)."""
    if spec.kind == "str":
        if not isinstance(value, str):
            return value, "must be a string"
        if not value.isprintable():  # no line breaks or control characters
            return value, "must be a single line of printable text"
        return value, _bound_problem(bounds, len(value))
    # bool is a subclass of int in Python but never a number in a datasheet.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value, ("must be an integer" if spec.kind == "int" else "must be a number")
    if spec.kind == "int":
        if not isinstance(value, int):
            return value, "must be an integer (write it without a decimal point)"
        if value < 1:
            return value, "must be an integer >= 1"
        return int(value), _bound_problem(bounds, value)
    # An int is compared as it is (exact, any size); float() only once it is
    # within the bounds, where it is exact (every bound is below 2**53).
    if isinstance(value, float) and not math.isfinite(value):
        return value, "must be finite"
    if spec.rule == "positive" and not value > 0:
        return value, "must be positive"
    if spec.rule == "nonneg" and not value >= 0:
        return value, "must be >= 0"
    if spec.rule == "efficiency" and not 0 < value <= 1:
        return value, "must satisfy 0 < x <= 1"
    problem = _bound_problem(bounds, value)
    if problem is not None:
        return value, problem
    return float(value), None


def _cross_checks(source: str, v: dict[str, dict[str, Any]]) -> list[str]:
    problems: list[str] = []

    def need(ok: bool, section: str, key: str, text: str) -> None:
        if not ok:
            problems.append(_problem(source, section, key, text, v[section][key]))

    boom, cable, grab, luff = v["boom"], v["cable"], v["grab"], v["luff_drive"]
    carriage = v["upper_carriage"]
    if carriage.get("slew_friction_stiffness_nm_rad") is not None:
        need(carriage["slew_friction_nm"] > 0.0, "upper_carriage", "slew_friction_stiffness_nm_rad",
             "needs slew_friction_nm > 0 (a ring without friction has nothing to stick with)")
    need(boom["luff_max_deg"] < 90.0, "boom", "luff_max_deg", "must be less than 90")
    need(boom["luff_min_deg"] < boom["luff_max_deg"], "boom", "luff_min_deg",
         f"must be less than luff_max_deg = {boom['luff_max_deg']!r}")
    need(boom["com_from_pivot_m"] <= boom["length_m"], "boom", "com_from_pivot_m",
         f"must not exceed length_m = {boom['length_m']!r}")
    need(cable["length_min_m"] < cable["length_max_m"], "cable", "length_min_m",
         f"must be less than length_max_m = {cable['length_max_m']!r}")
    need(grab["com_below_attachment_m"] <= grab["height_m"], "grab", "com_below_attachment_m",
         f"must not exceed height_m = {grab['height_m']!r} (centre of mass inside the grab)")
    need(luff["rod_diameter_m"] < luff["piston_diameter_m"], "luff_drive", "rod_diameter_m",
         f"must be less than piston_diameter_m = {luff['piston_diameter_m']!r}")
    need(luff["boom_attach_m"] <= boom["length_m"], "luff_drive", "boom_attach_m",
         f"must not exceed [boom] length_m = {boom['length_m']!r}")
    for drive in ("slew_drive", "luff_drive"):
        d = v[drive]
        need(d["tank_pressure_pa"] < d["supply_pressure_pa"], drive, "tank_pressure_pa",
             f"must be less than supply_pressure_pa = {d['supply_pressure_pa']!r}")
        need(d["supply_pressure_pa"] <= d["relief_pressure_pa"], drive, "supply_pressure_pa",
             f"must not exceed relief_pressure_pa = {d['relief_pressure_pa']!r}")
    if not problems:
        # d(L^2)/d(luff) = 2 a (base_x sin(luff) - base_z cos(luff)). This is a
        # sinusoid in luff, and the luff range is narrower than 180 deg, so
        # being positive at both ends means positive over the whole range.
        for key in ("luff_min_deg", "luff_max_deg"):
            angle = math.radians(boom[key])
            slope = luff["base_x_m"] * math.sin(angle) - luff["base_z_m"] * math.cos(angle)
            if not slope > 0.0:
                problems.append(_problem(
                    source, "luff_drive", "base_z_m",
                    f"with base_x_m = {luff['base_x_m']!r} the mast cylinder does not lengthen "
                    f"as the boom rises at [boom] {key} = {boom[key]!r} (extending it must raise the boom)",
                    luff["base_z_m"]))
                break
    return problems


def parse_datasheet(mapping: Mapping[str, Any], source: str = "<datasheet>") -> Datasheet:
    """Validate a parsed TOML mapping and build the Datasheet (defaults resolved)."""
    if not isinstance(mapping, Mapping):
        raise DatasheetError(f"{source}: datasheet must be a table of sections (got {mapping!r})")
    problems: list[str] = []
    for name, content in mapping.items():
        if name not in _SCHEMA:
            problems.append(_problem(source, name, None,
                                     f"unknown section (known: {', '.join(_SCHEMA)})"))
    values: dict[str, dict[str, Any]] = {}
    for section, (_, keys) in _SCHEMA.items():
        content = mapping.get(section)
        if content is None:
            problems.append(_problem(source, section, None, "missing section"))
            continue
        if not isinstance(content, Mapping):
            problems.append(_problem(source, section, None, "must be a table", content))
            continue
        for key, value in content.items():
            if key not in keys:
                problems.append(_problem(source, section, key, "unknown key", value))
        parsed: dict[str, Any] = {}
        for key, spec in keys.items():
            if key in content:
                value, text = _check_value(spec, content[key], PLAUSIBLE_BOUNDS[section][key])
                if text is not None:
                    problems.append(_problem(source, section, key, text, content[key]))
                    continue
                parsed[key] = value
            elif spec.default is None:
                problems.append(_problem(source, section, key, "missing required key"))
            else:
                default = spec.default(parsed) if callable(spec.default) else spec.default
                if default is not None:
                    parsed[key] = default
        values[section] = parsed
    if problems:
        raise DatasheetError(problems)
    problems = _cross_checks(source, values)
    if problems:
        raise DatasheetError(problems)
    sections = {name: cls(**values[name]) for name, (cls, _) in _SCHEMA.items()}
    return Datasheet(**sections, source=source)


def load_datasheet(path: str | Path) -> Datasheet:
    """Read and validate a datasheet TOML file; errors name the file as given."""
    source = str(path)
    raw = Path(path).read_bytes()
    try:
        mapping = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise DatasheetError(f"{source}: not UTF-8 ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise DatasheetError(f"{source}: invalid TOML ({exc})") from None
    except RecursionError:
        raise DatasheetError(f"{source}: invalid TOML (arrays or tables nested too deeply)") from None
    except ValueError as exc:
        # tomllib lets Python's int() refuse an integer of more than 4300 digits.
        raise DatasheetError(f"{source}: invalid TOML ({exc})") from None
    return parse_datasheet(mapping, source)


def _as_mapping(ds: Datasheet) -> dict[str, dict[str, Any]]:
    # An optional key left out (None) stays out: its absence is its value.
    return {name: {k: v for k, v in dataclasses.asdict(getattr(ds, name)).items() if v is not None}
            for name in _SCHEMA}


def save_datasheet(ds: Datasheet, path: str | Path) -> None:
    """Write every key (defaults included) as TOML that load_datasheet reads back equal.

    The datasheet is validated first, so a hand-built invalid one is refused
    (DatasheetError naming `path`) instead of written.
    """
    mapping = _as_mapping(ds)
    parse_datasheet(mapping, str(path))
    header = f"# grabtwin datasheet (format: spec/datasheet.md), from {ds.source}\n\n"
    # tomli_w writes floats with repr, so every value round-trips bit for bit.
    Path(path).write_text(header + tomli_w.dumps(mapping), encoding="utf-8")


def flat_values(ds: Datasheet) -> dict[str, float | int | str]:
    """All values as {"section.key": value}, in datasheet order."""
    return {f"{section}.{key}": value
            for section, content in _as_mapping(ds).items() for key, value in content.items()}


def with_values(ds: Datasheet, changes: Mapping[str, float | int | str]) -> Datasheet:
    """A copy of `ds` with {"section.key": value} changed, re-validated as a whole.

    Defaults were resolved when `ds` was built, so changing boom.length_m does
    not move com_from_pivot_m. Errors name the key, also an unknown one.
    """
    mapping = _as_mapping(ds)
    problems: list[str] = []
    for dotted, value in changes.items():
        section, dot, key = str(dotted).partition(".")
        if not dot or not key:
            problems.append(f"{ds.source}: {dotted!r}: key must be written 'section.key' (got {value!r})")
        elif section not in mapping:
            problems.append(_problem(ds.source, section, key,
                                     f"unknown section in '{dotted}' (known: {', '.join(_SCHEMA)})", value))
        elif key not in _SCHEMA[section][1]:
            problems.append(_problem(ds.source, section, key, f"unknown key '{dotted}'", value))
        else:
            mapping[section][key] = value
    if problems:
        raise DatasheetError(problems)
    return parse_datasheet(mapping, ds.source)


__all__ = [
    "DatasheetError", "PLAUSIBLE_BOUNDS", "MachineInfo", "UpperCarriage", "Boom", "Cable", "Grab", "SlewDrive",
    "LuffDrive", "Datasheet", "load_datasheet", "parse_datasheet", "save_datasheet",
    "flat_values", "with_values",
]
