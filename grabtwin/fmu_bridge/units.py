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
