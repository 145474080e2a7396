"""Unit table of the machine-log contract (spec/machine-log.md, "Units").

Each quantity lists the units a log column may carry in square brackets and
the factor that converts a value in that unit to SI. The tables are read-only
so that no caller can widen the contract at run time.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Mapping

# Quantity -> {unit as written in a header: factor to SI}. The first unit of
# each quantity is the SI unit that applies when a column has no brackets.
UNIT_FACTORS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "time": MappingProxyType({"s": 1.0, "ms": 1e-3}),
        "angle": MappingProxyType({"rad": 1.0, "deg": math.pi / 180.0}),
        "angular rate": MappingProxyType({"rad/s": 1.0, "deg/s": math.pi / 180.0}),
        "length": MappingProxyType({"m": 1.0, "mm": 1e-3}),
        "speed": MappingProxyType({"m/s": 1.0, "mm/s": 1e-3}),
        "pressure": MappingProxyType({"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "bar": 1e5}),
        # "%" is the lever command in percent of full stroke: -100 ... 100.
        "valve command": MappingProxyType({"1": 1.0, "%": 1e-2}),
    }
)

# Every unit the contract accepts, for any column (an unknown column may carry
# one of these, but nothing else).
ACCEPTED_UNITS: frozenset[str] = frozenset(u for units in UNIT_FACTORS.values() for u in units)

REQUIRED_COLUMNS: tuple[str, ...] = ("time", "slew_angle", "luff_angle", "cable_length")

# The only columns whose cells may be empty (sensor dropouts).
PRESSURE_COLUMNS: tuple[str, ...] = ("p_slew_a", "p_slew_b", "p_luff_piston", "p_luff_rod")

VALVE_COLUMNS: tuple[str, ...] = ("valve_slew", "valve_luff")

# Column -> quantity, for every column the contract lists.
COLUMN_QUANTITY: Mapping[str, str] = MappingProxyType(
    {
        "time": "time",
        "slew_angle": "angle",
        "slew_rate": "angular rate",
        "luff_angle": "angle",
        "luff_rate": "angular rate",
        "cable_length": "length",
        "cable_rate": "speed",
        **{name: "pressure" for name in PRESSURE_COLUMNS},
        **{name: "valve command" for name in VALVE_COLUMNS},
        "grab_x": "length",
        "grab_y": "length",
        "grab_z": "length",
    }
)

# Joint-state column -> the column that logs its rate.
RATE_COLUMN: Mapping[str, str] = MappingProxyType(
    {"slew_angle": "slew_rate", "luff_angle": "luff_rate", "cable_length": "cable_rate"}
)


def si_unit(quantity: str) -> str:
    """SI unit of `quantity`, the one a column without brackets is in."""
    return next(iter(UNIT_FACTORS[quantity]))
