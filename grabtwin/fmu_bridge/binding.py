"""Check a mapping against an FMU's modelDescription and resolve value references.

Pure functions of (mapping, model description, values): nothing here loads a
binary, so a mapping can be checked against a supplier's FMU without running it.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .errors import FmuMappingError
from .mapping import FmuMapping, ParameterMap, SignalMap
from .units import QUANTITY_DIMENSIONS, UNITS, dimension_text, dimensions_match, fmu_unit

# Variable types the bridge can exchange, per FMI major version.
REAL_TYPES: Mapping[str, tuple[str, ...]] = {"2": ("Real",), "3": ("Float64",)}
PARAMETER_TYPES: Mapping[str, tuple[str, ...]] = {
    "2": ("Real", "Integer", "Enumeration"),
    "3": (
        "Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16",
        "Int32", "UInt32", "Int64", "UInt64", "Enumeration",
    ),
}
_FLOAT_TYPES = ("Real", "Float64", "Float32")


@dataclass(frozen=True)
class BoundSignal:
    """A mapped signal with the conversion that holds for this FMU:
    twin value (SI) = sign * (scale * FMU value + offset)."""

    map: SignalMap
    value_reference: int
    scale: float = 1.0  # SI per FMU unit: the mapping's unit, or the FMU's own definition
    offset: float = 0.0  # SI at FMU value zero (an FMI unit's offset)

    @property
    def in_factor(self) -> float:
        """FMU value = SI * in_factor + in_offset."""
        return self.map.sign / self.scale

    @property
    def in_offset(self) -> float:
        return -self.offset / self.scale if self.offset else 0.0

    @property
    def out_factor(self) -> float:
        """SI = FMU value * out_factor + out_offset."""
        return self.map.sign * self.scale

    @property
    def out_offset(self) -> float:
        return self.map.sign * self.offset if self.offset else 0.0


@dataclass(frozen=True)
class BoundParameter:
    map: ParameterMap
    value_reference: int
    type: str  # the FMU variable's type, e.g. "Real", "Integer", "Float64", "Int32"
    factor: float = 1.0  # FMU value = source value * factor + offset
    offset: float = 0.0


@dataclass(frozen=True)
class BoundMapping:
    """A mapping whose every variable exists in the FMU with a fitting causality and type."""

    mapping: FmuMapping
    fmi_major: str  # "2" or "3"
    model_identifier: str
    instantiation_token: str
    variable_step: bool  # canHandleVariableCommunicationStepSize
    inputs: tuple[BoundSignal, ...]
    effort: BoundSignal
    pressures: tuple[BoundSignal, ...]
    parameters: tuple[BoundParameter, ...]
    log_categories: tuple[str, ...]


def bind_mapping(mapping: FmuMapping, model_description: Any, fmu_name: str) -> BoundMapping:
    """Resolve `mapping` against a fmpy ModelDescription; FmuMappingError on any mismatch.

    `fmu_name` is how messages call the FMU (its path). Raises ValueError-derived
    FmuMappingError only: a model-exchange-only or FMI 1.0 FMU is the caller's
    check (it is a property of the FMU, not of the mapping).
    """
    md = model_description
    major = str(md.fmiVersion).split(".")[0]
    if major not in REAL_TYPES:
        raise ValueError(f"unsupported FMI version {md.fmiVersion!r}")
    variables = {v.name: v for v in md.modelVariables}

    def fail(where: str, problem: str) -> FmuMappingError:
        return FmuMappingError(f"{mapping.source}: {where}: {problem} (FMU {fmu_name})")

    def find(name: str, where: str, wanted_causality: tuple[str, ...]):
        var = variables.get(name)
        if var is None:
            close = difflib.get_close_matches(name, list(variables), n=6, cutoff=0.5)
            if not close:
                # Nothing similar: list what would fit the role instead.
                close = [v.name for v in md.modelVariables if v.causality in wanted_causality][:12]
                hint = f"; the FMU's {'/'.join(wanted_causality)} variables: {', '.join(close) or 'none'}"
            else:
                hint = f"; close names: {', '.join(close)}"
            raise fail(where, f"FMU has no variable {name!r}{hint}")
        return var

    definitions = getattr(md, "unitDefinitions", None) or ()

    def declared_unit(var):
        declared = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
        # What the FMU says the unit is: its own <BaseUnit> definition, else our
        # table's entry of the symbol. An undefined, unknown symbol is the
        # supplier's spelling and the mapping's unit stands.
        return declared, fmu_unit(declared, definitions)

    def same_scale(a: float, b: float) -> bool:
        return abs(a - b) <= 1e-12 * max(abs(a), abs(b))

    def refuse_dimensions(var, declared, known, unit, where: str, role: str) -> FmuMappingError:
        return fail(
            f"{where}.unit",
            f"mapping says {unit.symbol!r} ({unit.quantity}, {dimension_text(QUANTITY_DIMENSIONS[unit.quantity])}) "
            f"but the FMU declares {var.name!r} in {declared!r} ({known.describe()}){role}",
        )

    def check_unit(var, entry: SignalMap, where: str) -> tuple[float, float]:
        """(scale, offset) from this FMU variable's unit to SI, checked against the mapping."""
        declared, known = declared_unit(var)
        unit = entry.unit
        if known is None:
            return unit.to_si, 0.0
        if not dimensions_match(known.dimensions, unit.quantity):
            role = ""
            if entry.signal in ("position", "rate", "effort"):
                role = (f"; the mapping drives a {mapping.joint} actuator, whose {entry.signal} "
                        f"is {_article(unit.quantity)} {unit.quantity}")
            raise refuse_dimensions(var, declared, known, unit, where, role)
        if same_scale(known.factor, unit.to_si) and known.offset == 0.0:
            return unit.to_si, 0.0
        if declared in UNITS:
            # The mapping could have named the FMU's unit and named another.
            raise fail(
                f"{where}.unit",
                f"mapping says {unit.symbol!r} but the FMU declares {var.name!r} in {declared!r} "
                f"(= {known.factor:g} {_si_symbol(unit.quantity)}"
                f"{f' + {known.offset:g}' if known.offset else ''})",
            )
        # A unit our table does not list (MN.m, l/min, bar gauge): the mapping
        # names its quantity, the FMU's own definition gives the conversion.
        return known.factor, known.offset

    def check_parameter_unit(var, p: ParameterMap, where: str) -> tuple[float, float]:
        """(factor, offset): FMU value = source value * factor + offset."""
        declared, known = declared_unit(var)
        if known is None or p.source == "literal" or p.scaled:
            return p.factor, 0.0
        source_to_si = p.factor * (p.unit.to_si if p.unit is not None else 1.0)
        if p.unit is not None and not dimensions_match(known.dimensions, p.unit.quantity):
            raise refuse_dimensions(var, declared, known, p.unit, where, "")
        if same_scale(known.factor, p.unit.to_si if p.unit is not None else 1.0) and known.offset == 0.0:
            return p.factor, 0.0
        if declared in UNITS:
            if p.unit is None:
                raise fail(
                    where,
                    f"the FMU declares {var.name!r} in {declared!r} but the mapping hands it SI; "
                    f'add unit = "{declared}"',
                )
            raise fail(
                f"{where}.unit",
                f"mapping says {p.unit.symbol!r} but the FMU declares {var.name!r} in {declared!r}",
            )
        # The FMU's own definition converts the SI value: fmu = (si - offset) / factor.
        return source_to_si / known.factor, (-known.offset / known.factor if known.offset else 0.0)

    def bind_signal(entry: SignalMap, where: str, causality: str) -> BoundSignal:
        var = find(entry.variable, where, (causality,))
        if var.causality != causality:
            raise fail(
                where,
                f"FMU variable {var.name!r} has causality {var.causality!r}; an entry under "
                f"{where.split()[0]} must be an {causality}",
            )
        if var.type not in REAL_TYPES[major]:
            raise fail(where, f"FMU variable {var.name!r} is {var.type}; the bridge exchanges {REAL_TYPES[major][0]} only")
        scale, offset = check_unit(var, entry, where)
        return BoundSignal(entry, var.valueReference, scale, offset)

    inputs = tuple(bind_signal(s, f"[inputs] {s.signal}", "input") for s in mapping.inputs)
    effort = bind_signal(mapping.effort, "[outputs] effort", "output")
    pressures = tuple(
        bind_signal(s, f"[outputs.pressures] {s.signal}", "output") for s in mapping.pressures
    )

    parameters = []
    for p in mapping.parameters:
        where = f"[parameters] {p.variable}"
        var = find(p.variable, where, ("parameter",))
        settable = var.causality == "parameter" or (
            var.causality in ("local", "output")
            and var.variability != "constant"
            and var.initial in ("exact", "approx")
        )
        if not settable:
            raise fail(
                where,
                f"FMU variable {var.name!r} (causality {var.causality!r}, variability "
                f"{var.variability!r}, initial {var.initial!r}) cannot be set before initialisation",
            )
        if var.type not in PARAMETER_TYPES[major]:
            raise fail(where, f"FMU variable {var.name!r} is {var.type}; supported: {', '.join(PARAMETER_TYPES[major])}")
        factor, offset = check_parameter_unit(var, p, where)
        parameters.append(BoundParameter(p, var.valueReference, var.type, factor, offset))

    cs = md.coSimulation
    return BoundMapping(
        mapping=mapping,
        fmi_major=major,
        model_identifier=cs.modelIdentifier if cs is not None else "",
        instantiation_token=md.guid if major == "2" else (md.instantiationToken or md.guid),
        variable_step=bool(cs.canHandleVariableCommunicationStepSize) if cs is not None else False,
        inputs=inputs,
        effort=effort,
        pressures=pressures,
        parameters=tuple(parameters),
        log_categories=tuple(c.name for c in md.logCategories),
    )


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _si_symbol(quantity: str) -> str:
    return next(u.symbol for u in UNITS.values() if u.quantity == quantity and u.to_si == 1.0)


def resolve_parameters(
    bound: BoundMapping,
    datasheet_values: Mapping[str, Any],
    twin_values: Mapping[str, float],
) -> tuple[tuple[BoundParameter, float | int], ...]:
    """The value each mapped parameter gets, in the FMU's unit and type.

    `datasheet_values` is `flat_values(datasheet)`; `twin_values` the run-time
    values the twin supplies (SI). Errors name the mapping file and the entry.
    """
    source = bound.mapping.source
    out = []
    for bp in bound.parameters:
        p = bp.map
        where = f"{source}: [parameters] {p.variable}"
        if p.source == "literal":
            value: Any = p.literal
        else:
            pool = datasheet_values if p.source == "datasheet" else twin_values
            label = "datasheet key" if p.source == "datasheet" else "twin value"
            if p.name not in pool:
                if p.source == "twin":
                    # The twin supplies few values: list them all.
                    hint = f"; supplied: {', '.join(sorted(pool)) or 'none'}"
                else:
                    close = difflib.get_close_matches(p.name, list(pool), n=5, cutoff=0.6)
                    hint = f"; close: {', '.join(close)}" if close else ""
                raise FmuMappingError(f"{where}: {label} {p.name!r} not supplied{hint}")
            raw = pool[p.name]
            if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                raise FmuMappingError(f"{where}: {label} {p.name!r} is {raw!r}, not a number")
            value = raw * bp.factor if bp.factor != 1.0 else raw
            if bp.offset:
                value = value + bp.offset
        if not math.isfinite(value):
            raise FmuMappingError(f"{where}: value {value!r} is not finite")
        if bp.type not in _FLOAT_TYPES:
            # Integer parameters (a motor count) must arrive exactly, not rounded.
            if float(value) != round(value):
                raise FmuMappingError(
                    f"{where}: FMU variable is {bp.type} but the value is {value!r}, not a whole number"
                )
            value = int(round(value))
        else:
            value = float(value)
        out.append((bp, value))
    return tuple(out)
