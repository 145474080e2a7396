"""Units a mapping file may name: the machine-log table plus force and torque.

The machine-log contract (grabtwin.io.units) owns the log units; an FMU also
speaks in efforts, so force and torque are added here rather than widening the
log contract. Every unit symbol belongs to exactly one quantity, so a mapping
entry needs only the symbol.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from grabtwin.io.units import UNIT_FACTORS as LOG_UNIT_FACTORS

EFFORT_UNIT_FACTORS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "force": MappingProxyType({"N": 1.0, "kN": 1e3}),
        "torque": MappingProxyType({"N.m": 1.0, "kN.m": 1e3}),
    }
)


@dataclass(frozen=True)
class Unit:
    """A unit symbol, its quantity and the factor that takes a value in it to SI."""

    symbol: str
    quantity: str
    to_si: float


def _build_table() -> Mapping[str, Unit]:
    table: dict[str, Unit] = {}
    for quantities in (LOG_UNIT_FACTORS, EFFORT_UNIT_FACTORS):
        for quantity, units in quantities.items():
            for symbol, factor in units.items():
                # A symbol in two quantities would make a mapping entry ambiguous.
                if symbol in table:
                    raise RuntimeError(f"unit {symbol!r} is listed under two quantities")
                table[symbol] = Unit(symbol, quantity, factor)
    return MappingProxyType(table)


UNITS: Mapping[str, Unit] = _build_table()

# Quantities a joint coordinate, its rate and its effort come in, by joint kind.
# The bridge couples one actuator coordinate: the slew angle (rotational) or a
# cylinder stroke (linear); the backend converts to its own joint.
JOINT_QUANTITIES: Mapping[str, Mapping[str, str]] = MappingProxyType(
    {
        "rotational": MappingProxyType(
            {"position": "angle", "rate": "angular rate", "effort": "torque"}
        ),
        "linear": MappingProxyType({"position": "length", "rate": "speed", "effort": "force"}),
    }
)


def lookup_unit(symbol: str) -> Unit:
    """The unit called `symbol`; KeyError listing the accepted symbols otherwise."""
    try:
        return UNITS[symbol]
    except KeyError:
        raise KeyError(
            f"unknown unit {symbol!r}; accepted: {', '.join(sorted(UNITS))}"
        ) from None


# -- the FMU's own unit definitions (FMI 2.0 / 3.0 <UnitDefinitions>) ---------

# Exponents of a <BaseUnit>, in this order.
BASE_UNITS: tuple[str, ...] = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_RAD = BASE_UNITS.index("rad")


def _dims(**exponents: int) -> tuple[int, ...]:
    return tuple(exponents.get(b, 0) for b in BASE_UNITS)


# Dimensions of each quantity a mapping can name, as FMI base-unit exponents.
QUANTITY_DIMENSIONS: Mapping[str, tuple[int, ...]] = MappingProxyType(
    {
        "time": _dims(s=1),
        "angle": _dims(rad=1),
        "angular rate": _dims(rad=1, s=-1),
        "length": _dims(m=1),
        "speed": _dims(m=1, s=-1),
        "pressure": _dims(kg=1, m=-1, s=-2),
        "valve command": _dims(),
        "force": _dims(kg=1, m=1, s=-2),
        "torque": _dims(kg=1, m=2, s=-2),
    }
)


@dataclass(frozen=True)
class FmuUnit:
    """What an FMU says one of its units is: SI value = factor * value + offset."""

    symbol: str
    dimensions: tuple[int, ...]  # exponents of BASE_UNITS
    factor: float
    offset: float
    defined: bool  # True: from the FMU's <BaseUnit>; False: the symbol is in our table

    def describe(self) -> str:
        if not any(self.dimensions):
            return "dimensionless"
        quantity = quantity_of(self.dimensions)
        text = dimension_text(self.dimensions)
        return f"{quantity}, {text}" if quantity else text


def dimension_text(dimensions: tuple[int, ...]) -> str:
    """E.g. kg.m2.s-2; "1" for a dimensionless unit."""
    parts = [b if e == 1 else f"{b}{e}" for b, e in zip(BASE_UNITS, dimensions) if e]
    return ".".join(parts) or "1"


def quantity_of(dimensions: tuple[int, ...]) -> str | None:
    """The quantity with these dimensions (rad counts only where it is declared)."""
    for quantity, dims in QUANTITY_DIMENSIONS.items():
        if dims == dimensions:
            return quantity
    for quantity, dims in QUANTITY_DIMENSIONS.items():
        if dimensions_match(dimensions, quantity):
            return quantity
    return None


def dimensions_match(dimensions: tuple[int, ...], quantity: str) -> bool:
    """Whether an FMU unit of `dimensions` can carry `quantity`.

    The radian is dimensionless in SI and many tools leave it out of their
    base units (rad/s declared as s-1): a unit that declares no rad exponent
    matches an angle as well as a plain number. Every other exponent must agree."""
    wanted = QUANTITY_DIMENSIONS[quantity]
    others = all(a == b for i, (a, b) in enumerate(zip(dimensions, wanted)) if i != _RAD)
    return others and dimensions[_RAD] in (0, wanted[_RAD])


def fmu_unit(symbol: str | None, definitions) -> FmuUnit | None:
    """What the FMU's unit `symbol` is: its <UnitDefinitions> entry with a
    <BaseUnit> (fmpy Unit objects in `definitions`), else our table's entry
    of that symbol; None when neither says (the mapping's unit then stands)."""
    if not symbol:
        return None
    for unit in definitions or ():
        if unit.name == symbol and unit.baseUnit is not None:
            b = unit.baseUnit
            dims = tuple(int(getattr(b, name, 0) or 0) for name in BASE_UNITS)
            return FmuUnit(symbol, dims, float(b.factor), float(b.offset), True)
    known = UNITS.get(symbol)
    if known is not None:
        return FmuUnit(symbol, QUANTITY_DIMENSIONS[known.quantity], known.to_si, 0.0, False)
    return None
