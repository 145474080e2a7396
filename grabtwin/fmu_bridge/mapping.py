"""Mapping file: which FMU variable carries which twin signal, in which unit.

A mapping file lets a component manufacturer's co-simulation FMU stand in for
ours without a code change. It is TOML:

    [fmu]
    path = "supplier_slew.fmu"     # relative to the mapping file
    # builtin = "slew_drive"       # or one of our own FMUs (grabtwin.fmus)

    [inputs]                       # twin signal -> FMU input, converted from SI
    valve = { variable = "u_valve", unit = "%" }
    rate = { variable = "w_carriage", unit = "deg/s" }
    # position = { variable = "x", unit = "mm" }

    [outputs]                      # FMU output -> twin signal, converted to SI
    effort = { variable = "T_out", unit = "kN.m" }

    [outputs.pressures]            # machine-log pressure column -> FMU output
    p_slew_a = { variable = "pA", unit = "bar" }

    [parameters]                   # FMU parameter <- value
    Disp = { key = "slew_drive.motor_displacement_m3", scale = 1e6 }
    p_sup = { key = "slew_drive.supply_pressure_pa", unit = "bar" }
    pA0 = { twin = "p_slew_a", unit = "bar" }
    n_poles = 4                    # a literal, in the FMU's own unit

Signals: `position` and `rate` are the actuator coordinate the backend hands
over (slew angle, or a cylinder stroke), `valve` the operator command, `effort`
the torque or force on that coordinate, positive accelerating it positive.
Every entry may carry `sign = -1` where the FMU counts the other way round.

Parameter sources: `key` a datasheet value by its "section.key" (SI; a key
ending in `_deg` is converted to rad unless `unit = "deg"`); `twin` a value
the twin supplies when it opens the coupling (SI), e.g. start pressures named
by their log column or derived geometry such as `luff_stroke_max_m`; a bare
number or `value` a literal in the FMU's own unit. `unit` converts the SI
value to that unit, `scale` then multiplies it. FMU parameters the mapping
leaves out keep the FMU's own start values.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grabtwin.io.units import PRESSURE_COLUMNS

from .errors import FmuMappingError
from .units import JOINT_QUANTITIES, Unit, lookup_unit

INPUT_SIGNALS: tuple[str, ...] = ("position", "rate", "valve")
PARAMETER_SOURCES: tuple[str, ...] = ("datasheet", "twin", "literal")

_TOP_LEVEL = ("fmu", "inputs", "outputs", "parameters")
_SIGNAL_KEYS = ("variable", "unit", "sign")
_PARAMETER_KEYS = ("key", "twin", "value", "unit", "scale")
_DEG = lookup_unit("deg")
# Which drive each machine-log pressure column belongs to, and the kind of
# actuator coordinate that drive's FMU is coupled on (grabtwin.twin.drives:
# the slew angle; the luff cylinders' stroke).
PRESSURE_DRIVES: Mapping[str, str] = {
    "p_slew_a": "slew", "p_slew_b": "slew", "p_luff_piston": "luff", "p_luff_rod": "luff",
}
DRIVE_JOINTS: Mapping[str, str] = {"slew": "rotational", "luff": "linear"}


@dataclass(frozen=True)
class SignalMap:
    """One twin signal carried by one FMU variable."""

    signal: str  # "position", "rate", "valve", "effort" or a log pressure column
    variable: str  # FMU variable name
    unit: Unit  # unit of the FMU variable
    sign: float  # +1.0, or -1.0 where the FMU counts the other way round

    @property
    def fmu_per_si(self) -> float:
        """FMU value = SI value * this."""
        return self.sign / self.unit.to_si

    @property
    def si_per_fmu(self) -> float:
        """SI value = FMU value * this."""
        return self.sign * self.unit.to_si


@dataclass(frozen=True)
class ParameterMap:
    """Where one FMU parameter's value comes from."""

    variable: str  # FMU variable name
    source: str  # "datasheet", "twin" or "literal"
    name: str | None  # datasheet "section.key" or twin value name; None for a literal
    literal: float | int | None  # the value itself for a literal, else None
    factor: float  # FMU value = source value * factor (1.0 for a literal)
    unit: Unit | None = None  # the FMU-side unit the mapping names, if any
    scaled: bool = False  # a `scale` was given: the FMU unit is the mapping's own business


@dataclass(frozen=True)
class FmuMapping:
    """A validated mapping file (not yet checked against the FMU: that happens on open)."""

    source: str  # the mapping file, for messages
    fmu_path: Path | None  # absolute; None for a builtin FMU
    builtin: str | None  # name of one of our FMUs; None for a file
    joint: str  # "rotational" or "linear", from the effort's unit
    inputs: tuple[SignalMap, ...]
    effort: SignalMap
    pressures: tuple[SignalMap, ...]
    parameters: tuple[ParameterMap, ...]

    @property
    def datasheet_keys(self) -> tuple[str, ...]:
        """Datasheet "section.key" names the parameters read."""
        return tuple(p.name for p in self.parameters if p.source == "datasheet")  # type: ignore[misc]

    @property
    def twin_names(self) -> tuple[str, ...]:
        """Names of the values the twin must supply when it opens the coupling."""
        return tuple(p.name for p in self.parameters if p.source == "twin")  # type: ignore[misc]

    @property
    def input_signals(self) -> tuple[str, ...]:
        return tuple(s.signal for s in self.inputs)


def builtin_mapping_path(name: str) -> Path:
    """The mapping file of one of our own FMUs, e.g. "slew_drive"."""
    import grabtwin.fmus

    path = Path(grabtwin.fmus.__file__).resolve().parent / name / "mapping.toml"
    if not path.is_file():
        raise FmuMappingError(f"{path}: no mapping file for builtin FMU {name!r}")
    return path


def load_mapping(path: str | Path) -> FmuMapping:
    """Read and validate a mapping file; FmuMappingError names the file and the key."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise FmuMappingError(f"{path}: cannot read mapping file: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[: exc.start].count(b"\n") + 1
        raise FmuMappingError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
            "a mapping file is TOML, which is UTF-8"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FmuMappingError(f"{path}: not valid TOML: {exc}") from exc
    except RecursionError:
        raise FmuMappingError(f"{path}: not valid TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # Python's int() refuses an integer of more than 4300 digits
        raise FmuMappingError(f"{path}: not valid TOML: {exc}") from None
    return parse_mapping(data, source=str(path), base_dir=path.resolve().parent)


def parse_mapping(data: Mapping[str, Any], source: str = "<mapping>", base_dir: Path | None = None) -> FmuMapping:
    """Validate a mapping already read from TOML; `base_dir` resolves a relative FMU path."""

    def fail(where: str, problem: str) -> FmuMappingError:
        return FmuMappingError(f"{source}: {where}: {problem}")

    _reject_unknown(data, _TOP_LEVEL, source, "top level")
    for table in ("fmu", "inputs", "outputs"):
        if table not in data:
            raise fail(f"[{table}]", "missing table")
        if not isinstance(data[table], dict):
            raise fail(f"[{table}]", "must be a table")

    fmu_path, builtin = _parse_fmu(data["fmu"], fail, base_dir)

    outputs = data["outputs"]
    _reject_unknown(outputs, ("effort", "pressures"), source, "[outputs]")
    if "effort" not in outputs:
        raise fail("[outputs]", "missing key 'effort' (the torque or force the FMU delivers)")
    effort = _parse_signal(outputs["effort"], "effort", "[outputs] effort", fail)
    joint = next(
        (kind for kind, q in JOINT_QUANTITIES.items() if q["effort"] == effort.unit.quantity), None
    )
    if joint is None:
        raise fail(
            "[outputs] effort",
            f"unit {effort.unit.symbol!r} is a {effort.unit.quantity}; an effort is a torque or a force",
        )
    quantities = JOINT_QUANTITIES[joint]

    inputs_table = data["inputs"]
    _reject_unknown(inputs_table, INPUT_SIGNALS, source, "[inputs]")
    if not inputs_table:
        raise fail("[inputs]", f"maps no signal; map at least one of {', '.join(INPUT_SIGNALS)}")
    inputs = []
    for signal in INPUT_SIGNALS:  # fixed order, so the per-step path never sorts
        if signal not in inputs_table:
            continue
        entry = _parse_signal(inputs_table[signal], signal, f"[inputs] {signal}", fail)
        expected = "valve command" if signal == "valve" else quantities[signal]
        if entry.unit.quantity != expected:
            raise fail(
                f"[inputs] {signal}",
                f"unit {entry.unit.symbol!r} is a {entry.unit.quantity}; with a {effort.unit.quantity} "
                f"effort ({joint} actuator) {signal} must be a {expected}",
            )
        inputs.append(entry)

    pressures_table = outputs.get("pressures", {})
    if not isinstance(pressures_table, dict):
        raise fail("[outputs.pressures]", "must be a table")
    _reject_unknown(pressures_table, PRESSURE_COLUMNS, source, "[outputs.pressures]")
    pressures = []
    for column, raw in pressures_table.items():
        entry = _parse_signal(raw, column, f"[outputs.pressures] {column}", fail)
        if entry.unit.quantity != "pressure":
            raise fail(
                f"[outputs.pressures] {column}",
                f"unit {entry.unit.symbol!r} is a {entry.unit.quantity}, not a pressure",
            )
        pressures.append(entry)

    # The pressure columns say which drive the FMU is: its actuator must be
    # of that drive's kind (a linear FMU on the slew ring is nonsense in SI).
    drives = {PRESSURE_DRIVES[p.signal] for p in pressures if p.signal in PRESSURE_DRIVES}
    if len(drives) > 1:
        raise fail("[outputs.pressures]", "maps pressures of both the slew and the luff drive; "
                                          "one FMU drives one actuator")
    if drives:
        (drive,) = drives
        kind = DRIVE_JOINTS[drive]
        if kind != joint:
            columns = ", ".join(p.signal for p in pressures)
            raise fail(
                "[outputs] effort",
                f"unit {effort.unit.symbol!r} is a {effort.unit.quantity} ({joint} actuator) but the pressures "
                f"({columns}) are the {drive} drive's, a {kind} actuator: its effort is a "
                f"{JOINT_QUANTITIES[kind]['effort']}, its position a {JOINT_QUANTITIES[kind]['position']}",
            )

    parameters_table = data.get("parameters", {})
    if not isinstance(parameters_table, dict):
        raise fail("[parameters]", "must be a table")
    parameters = tuple(
        _parse_parameter(variable, raw, fail) for variable, raw in parameters_table.items()
    )

    # One FMU variable, one role: an input also set as a parameter would be
    # overwritten on the first step, which hides a mapping mistake.
    seen: dict[str, str] = {}
    roles = [(s.variable, f"[inputs] {s.signal}") for s in inputs]
    roles += [(p.variable, f"[parameters] {p.variable}") for p in parameters]
    for variable, where in roles:
        if variable in seen:
            raise fail(where, f"FMU variable {variable!r} is already mapped by {seen[variable]}")
        seen[variable] = where

    return FmuMapping(
        source=source,
        fmu_path=fmu_path,
        builtin=builtin,
        joint=joint,
        inputs=tuple(inputs),
        effort=effort,
        pressures=tuple(pressures),
        parameters=parameters,
    )


def _reject_unknown(table: Mapping[str, Any], allowed: tuple[str, ...], source: str, where: str) -> None:
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise FmuMappingError(
            f"{source}: {where}: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(allowed)}"
        )


def _parse_fmu(table: Mapping[str, Any], fail, base_dir: Path | None) -> tuple[Path | None, str | None]:
    allowed = ("path", "builtin")
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise fail("[fmu]", f"unknown key(s) {', '.join(map(repr, unknown))}; allowed: path, builtin")
    if ("path" in table) == ("builtin" in table):
        raise fail("[fmu]", "give exactly one of 'path' (an FMU file) or 'builtin' (one of ours)")
    if "builtin" in table:
        from grabtwin.fmus.build import FMU_NAMES

        name = table["builtin"]
        if not isinstance(name, str) or not name:
            raise fail("[fmu] builtin", "must be a non-empty string")
        if name not in FMU_NAMES:
            raise fail("[fmu] builtin", f"no builtin FMU {name!r}; grabtwin's own are: {', '.join(FMU_NAMES)}")
        return None, name
    raw = table["path"]
    if not isinstance(raw, str) or not raw:
        raise fail("[fmu] path", "must be a non-empty string")
    path = Path(raw)
    if not path.is_absolute():
        if base_dir is None:
            raise fail("[fmu] path", f"{raw!r} is relative but the mapping has no directory to resolve it")
        path = base_dir / path
    return path, None


def _parse_signal(raw: Any, signal: str, where: str, fail) -> SignalMap:
    if not isinstance(raw, dict):
        raise fail(where, 'must be a table like { variable = "name", unit = "bar" }')
    unknown = [k for k in raw if k not in _SIGNAL_KEYS]
    if unknown:
        raise fail(where, f"unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(_SIGNAL_KEYS)}")
    for key in ("variable", "unit"):
        if key not in raw:
            raise fail(where, f"missing key {key!r}")
        if not isinstance(raw[key], str) or not raw[key]:
            raise fail(f"{where}.{key}", "must be a non-empty string")
    try:
        unit = lookup_unit(raw["unit"])
    except KeyError as exc:
        raise fail(f"{where}.unit", exc.args[0]) from None
    sign = raw.get("sign", 1)
    if isinstance(sign, bool) or sign not in (1, -1):
        raise fail(f"{where}.sign", f"must be 1 or -1, got {sign!r}")
    return SignalMap(signal=signal, variable=raw["variable"], unit=unit, sign=float(sign))


def _is_number(value: Any) -> bool:
    # TOML booleans are Python bools, which are ints: exclude them explicitly.
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_finite(value: int | float) -> bool:
    """Finite as a float: a TOML integer beyond the float range is not (and
    math.isfinite would raise OverflowError on it)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _shown(value: Any) -> str:
    """repr, except for an integer too long to print usefully."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**20:
        return f"an integer of {len(str(abs(value)))} digits"
    return repr(value)


def _parse_parameter(variable: str, raw: Any, fail) -> ParameterMap:
    where = f"[parameters] {variable}"
    if _is_number(raw):
        raw = {"value": raw}
    if not isinstance(raw, dict):
        raise fail(where, 'must be a number or a table with one of key = "section.key", twin = "name", value = number')
    unknown = [k for k in raw if k not in _PARAMETER_KEYS]
    sources = [k for k in ("key", "twin", "value") if k in raw]
    if unknown or len(sources) != 1:
        hint = (
            "; an FMU variable name with dots must be quoted, e.g. \"a.b\" = ..."
            if unknown and not sources
            else ""
        )
        if unknown:
            problem = f"unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(_PARAMETER_KEYS)}"
        else:
            problem = "give exactly one of 'key' (datasheet), 'twin' (supplied at run time), 'value' (literal)"
        raise fail(where, problem + hint)

    if "value" in raw:
        value = raw["value"]
        if not _is_number(value) or not _is_finite(value):
            raise fail(f"{where}.value", f"must be a finite number, got {_shown(value)}")
        if "unit" in raw or "scale" in raw:
            raise fail(where, "a literal is in the FMU's own unit; 'unit' and 'scale' do not apply")
        return ParameterMap(variable, "literal", None, value, 1.0)

    source_key = sources[0]
    name = raw[source_key]
    if not isinstance(name, str) or not name:
        raise fail(f"{where}.{source_key}", "must be a non-empty string")
    source_to_si = 1.0
    if source_key == "key":
        section, dot, key = name.partition(".")
        if not dot or not section or not key or "." in key:
            raise fail(f"{where}.key", f'{name!r} is not a datasheet "section.key"')
        if key.endswith("_deg"):
            source_to_si = _DEG.to_si  # the datasheet's only non-SI unit

    factor = source_to_si
    unit = None
    if "unit" in raw:
        if not isinstance(raw["unit"], str):
            raise fail(f"{where}.unit", "must be a string")
        try:
            unit = lookup_unit(raw["unit"])
        except KeyError as exc:
            raise fail(f"{where}.unit", exc.args[0]) from None
        if source_to_si != 1.0 and unit.quantity != "angle":
            raise fail(f"{where}.unit", f"{name!r} is an angle; {unit.symbol!r} is a {unit.quantity}")
        factor /= unit.to_si
    if "scale" in raw:
        scale = raw["scale"]
        if not _is_number(scale) or not _is_finite(scale) or scale == 0:
            raise fail(f"{where}.scale", f"must be a finite non-zero number, got {_shown(scale)}")
        factor *= scale
        if not math.isfinite(factor) or factor == 0.0:
            raise fail(f"{where}.scale", f"{_shown(scale)} with the unit conversion overflows (or underflows) "
                                         "a 64-bit float")
    source = "datasheet" if source_key == "key" else "twin"
    return ParameterMap(variable, source, name, None, factor, unit, "scale" in raw)
