"""FMU parameter sets and mast-cylinder geometry from a machine datasheet.

Pure functions: a Datasheet in, plain values out. The parameter dictionaries
are keyed by the FMU variable names (see the modelDescription.xml files),
which for the datasheet values are the datasheet keys verbatim, so one FMU
build serves every machine. Which keys those are is read from each FMU's
mapping file (grabtwin/fmus/*/mapping.toml), the one place that says it.

Luff geometry (spec/datasheet.md, "Geometry conventions"): in the
upper-carriage x-z plane with the boom pivot at the origin, the cylinder's
rod pin sits at boom_attach_m (cos luff, sin luff) and its base pin at
(base_x_m, base_z_m); the cylinder force acts along base pin -> rod pin.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from grabtwin.model import luff_geometry as _geometry

if TYPE_CHECKING:  # pragma: no cover - typing only
    from grabtwin.io.datasheet import Datasheet

def _mapped_datasheet_keys(fmu: str) -> tuple[str, ...]:
    """The datasheet keys our FMU ``fmu`` reads, in its mapping file's order:
    the mapping (grabtwin/fmus/<fmu>/mapping.toml) is the one statement of
    which keys each FMU reads; the bridge couples through it, the
    calibration's list of keys an FMU reads (grabtwin.calibrate.objective)
    comes from it, and so do these tuples. Read with tomllib, not the
    bridge's parser, so that importing grabtwin.fmus never imports the
    bridge. Our FMUs' parameters are named by the datasheet key verbatim
    (``motors = { key = "slew_drive.motors" }``); a mapping that breaks that
    is a programming error."""
    path = Path(__file__).resolve().parent / fmu / "mapping.toml"
    with path.open("rb") as f:
        parameters = tomllib.load(f).get("parameters", {})
    keys = []
    for variable, entry in parameters.items():
        if not (isinstance(entry, dict) and "key" in entry):
            continue  # supplied by the twin, or a literal
        section, _, name = str(entry["key"]).partition(".")
        if section != fmu or name != variable or set(entry) != {"key"}:
            raise RuntimeError(f"{path}: [parameters] {variable}: our FMUs take the [{fmu}] key of the same "
                               f"name in SI, got {entry!r}")
        keys.append(name)
    return tuple(keys)


# [slew_drive] datasheet keys that are parameters of the slew drive FMU.
SLEW_DATASHEET_KEYS: tuple[str, ...] = _mapped_datasheet_keys("slew_drive")

# [luff_drive] datasheet keys that are parameters of the luff drive FMU; the
# pin positions are geometry the twin resolves into stroke and lever arm.
LUFF_DATASHEET_KEYS: tuple[str, ...] = _mapped_datasheet_keys("luff_drive")

_INTEGER_KEYS = frozenset({"motors", "cylinders"})


def _section_values(section: object, keys: tuple[str, ...]) -> dict[str, float | int]:
    return {k: int(getattr(section, k)) if k in _INTEGER_KEYS else float(getattr(section, k)) for k in keys}


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} must be finite")
    return value


def slew_parameters(ds: Datasheet, *, p_a_start: float, p_b_start: float) -> dict[str, float | int]:
    """Parameters of the slew drive FMU: every [slew_drive] key of `ds`, plus
    the start pressures of lines A and B (Pa). The FMU itself checks that the
    start pressures lie within tank..relief when it initialises."""
    params = _section_values(ds.slew_drive, SLEW_DATASHEET_KEYS)
    params["p_a_start"] = _finite("p_a_start", p_a_start)
    params["p_b_start"] = _finite("p_b_start", p_b_start)
    return params


def luff_parameters(
    ds: Datasheet, *, stroke_max_m: float, p_piston_start: float, p_rod_start: float
) -> dict[str, float | int]:
    """Parameters of the luff drive FMU: the [luff_drive] keys of `ds` the
    FMU uses, the stroke range (m, usually stroke_max_m(ds)) and the start
    chamber pressures (Pa)."""
    params = _section_values(ds.luff_drive, LUFF_DATASHEET_KEYS)
    params["stroke_max_m"] = _finite("stroke_max_m", stroke_max_m)
    params["p_piston_start"] = _finite("p_piston_start", p_piston_start)
    params["p_rod_start"] = _finite("p_rod_start", p_rod_start)
    return params


# The geometry lives with the model; re-exported here for the FMU's users.
cylinder_length_m = _geometry.cylinder_length_m
stroke_m = _geometry.stroke_m
stroke_max_m = _geometry.stroke_max_m
lever_arm_m = _geometry.lever_arm_m
