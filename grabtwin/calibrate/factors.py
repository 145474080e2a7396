"""Calibration factors: which datasheet values a calibration moves, and within which range.

A factor names a datasheet value by its flat key ("section.key", as
``grabtwin.io.datasheet.flat_values`` spells it) and gives its search interval
in SI units. The optimiser works in normalised coordinates u in [0, 1] per
factor; ``Factor.from_unit`` / ``Factor.to_unit`` are the only place that maps
between the two, so linear and logarithmic factors behave the same everywhere.

Factor files are TOML::

    [factors."grab.com_below_attachment_m"]
    low = 0.8          # with relative = true: times the datasheet value
    high = 1.3
    relative = true    # optional, default false (low/high in SI units)
    levels = 3         # optional, levels of a full-factorial design, default 3
    log_scale = false  # optional, sample/refine in log(value), default false
    if_absent = { low = 1e5, high = 1e7, start = 1e7 }
                       # optional, for a key the datasheet may leave out (a
                       # rigid boom): the absolute band then, and where the
                       # calibration starts in it (its ballpark)
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from grabtwin.io.datasheet import Datasheet, DatasheetError, flat_values, with_values

__all__ = [
    "Factor",
    "FactorError",
    "default_factors",
    "factor_values",
    "factors_from_mapping",
    "load_factors",
    "starting_values",
]


class FactorError(ValueError):
    """A factor definition is invalid; the message names the source, the factor and the problem."""


_FACTOR_FIELDS = frozenset({"low", "high", "relative", "levels", "log_scale", "if_absent"})
_IF_ABSENT_FIELDS = ("low", "high", "start")

DEFAULT_FACTORS_RESOURCE = "default_factors.toml"


@dataclass(frozen=True)
class Factor:
    """One calibrated datasheet value and its search interval [low, high] (SI units of the key)."""

    key: str
    low: float
    high: float
    levels: int = 3
    log_scale: bool = False
    # The value the calibration starts from where the datasheet leaves the key
    # out (its absence meaning something no number says: a rigid boom); None:
    # the datasheet's own value.
    start: float | None = None

    def __post_init__(self) -> None:
        problems = _factor_problems(self)
        if problems:
            raise FactorError(f"factor {self.key!r}: {problems[0]}")

    def from_unit(self, u: float) -> float:
        """Value at normalised coordinate u in [0, 1] (u outside is clipped: bounds are hard)."""
        u = min(1.0, max(0.0, float(u)))
        # The interval ends are returned exactly so that designs and refinement
        # hit the bounds bit-for-bit (exp(log()) round trips are not exact).
        if u == 0.0:
            return float(self.low)
        if u == 1.0:
            return float(self.high)
        if self.log_scale:
            value = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            value = self.low + u * (self.high - self.low)
        return min(self.high, max(self.low, value))

    def to_unit(self, value: float) -> float:
        """Normalised coordinate of a value, clipped to [0, 1]."""
        value = float(value)
        if self.log_scale:
            if value <= 0.0:
                return 0.0
            u = (math.log(value) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            u = (value - self.low) / (self.high - self.low)
        return min(1.0, max(0.0, u))

    def contains(self, value: float) -> bool:
        return self.low <= float(value) <= self.high


def _factor_problems(f: Factor) -> list[str]:
    problems: list[str] = []
    if not isinstance(f.key, str) or "." not in f.key:
        problems.append(f"key must be 'section.key', got {f.key!r}")
    for name in ("low", "high"):
        v = getattr(f, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            problems.append(f"{name} must be a finite number, got {v!r}")
    if problems:
        return problems
    if not f.low < f.high:
        problems.append(f"low ({f.low!r}) must be < high ({f.high!r})")
    if isinstance(f.levels, bool) or not isinstance(f.levels, int) or f.levels < 2:
        problems.append(f"levels must be an integer >= 2, got {f.levels!r}")
    if not isinstance(f.log_scale, bool):
        problems.append(f"log_scale must be true or false, got {f.log_scale!r}")
    elif f.log_scale and f.low <= 0.0:
        problems.append(f"log_scale needs low > 0, got low = {f.low!r}")
    if f.start is not None and not (isinstance(f.start, float) and f.low <= f.start <= f.high):
        problems.append(f"start must lie in [low, high] = [{f.low!r}, {f.high!r}], got {f.start!r}")
    return problems


def _type_problem(value: Any) -> str | None:
    """Why a datasheet value cannot be a continuous factor at all, or None."""
    # The datasheet parser keeps integer-kind keys (ropes, motors, cylinders) as
    # int and everything continuous as float, so the type is the schema's kind.
    if isinstance(value, (bool, int)):
        return "is an integer count in the datasheet; integer keys cannot be calibration factors"
    if not isinstance(value, float):
        return f"datasheet value is {type(value).__name__} {value!r}, not a number"
    return None


def _range_problem(datasheet: Datasheet, f: Factor) -> str | None:
    """The datasheet's own validation at both ends of the range (other values at the ballpark)."""
    # Reusing with_values keeps one source of truth for what a value may be
    # (positive, >= 0, efficiency <= 1, centre of mass inside the grab, ...).
    for end in (f.low, f.high):
        try:
            with_values(datasheet, {f.key: end})
        except DatasheetError as exc:
            return f"range [{f.low!r}, {f.high!r}] leaves the valid datasheet values: {exc}"
    return None


def factors_from_mapping(
    table: Mapping[str, Any], datasheet: Datasheet, source: str = "<factors>"
) -> tuple[Factor, ...]:
    """Factors from a parsed factor document ({"factors": {key: {...}}}), resolved against a datasheet.

    Relative ranges are multiplied by the datasheet's value of the key.
    """
    values = flat_values(datasheet)
    extra = sorted(set(table) - {"factors"})
    if extra:
        raise FactorError(f"{source}: unknown top-level key(s) {extra}; only [factors.\"section.key\"] tables are allowed")
    entries = table.get("factors")
    if not isinstance(entries, Mapping) or not entries:
        raise FactorError(f"{source}: no [factors.\"section.key\"] tables found")

    factors: list[Factor] = []
    for key, spec in entries.items():
        where = f"{source}: factor {key!r}"
        if not isinstance(spec, Mapping):
            raise FactorError(f"{where}: must be a table with low and high, got {spec!r}")
        absent = key not in values and key in optional_keys(datasheet)
        if key not in values and not absent:
            close = difflib.get_close_matches(key, list(values), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise FactorError(f"{where}: not a datasheet key{hint}")
        unknown = sorted(set(spec) - _FACTOR_FIELDS)
        if unknown:
            raise FactorError(f"{where}: unknown field(s) {unknown}; allowed: {sorted(_FACTOR_FIELDS)}")
        if absent:
            factors.append(_absent_factor(where, key, spec, datasheet))
            continue
        missing = [name for name in ("low", "high") if name not in spec]
        if missing:
            raise FactorError(f"{where}: missing field(s) {missing}")
        relative = spec.get("relative", False)
        if not isinstance(relative, bool):
            raise FactorError(f"{where}: relative must be true or false, got {relative!r}")
        low, high = spec["low"], spec["high"]
        for name, v in (("low", low), ("high", high)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise FactorError(f"{where}: {name} must be a finite number, got {v!r}")
        if not low < high:
            raise FactorError(f"{where}: low ({low!r}) must be < high ({high!r})")
        ballpark = values[key]
        problem = _type_problem(ballpark)
        if problem:
            raise FactorError(f"{where}: {problem}")
        if relative:
            if ballpark == 0:
                raise FactorError(
                    f"{where}: relative range of a datasheet value of 0 is empty; give an absolute range"
                )
            # A negative ballpark (signed geometry keys) flips the interval.
            low, high = sorted((float(low) * ballpark, float(high) * ballpark))
        try:
            factor = Factor(
                key=key,
                low=float(low),
                high=float(high),
                levels=spec.get("levels", 3),
                log_scale=spec.get("log_scale", False),
            )
        except FactorError as exc:
            raise FactorError(f"{source}: {exc}") from None
        problem = _range_problem(datasheet, factor)
        if problem:
            raise FactorError(f"{where}: {problem}")
        factors.append(factor)
    return tuple(factors)


def optional_keys(datasheet: Datasheet) -> set[str]:
    """The optional keys this datasheet leaves out ("section.key"): their
    absence is their value (grabtwin.io.datasheet)."""
    import dataclasses

    out = set()
    for section in dataclasses.fields(Datasheet):
        content = getattr(datasheet, section.name)
        if dataclasses.is_dataclass(content):
            out |= {f"{section.name}.{f.name}" for f in dataclasses.fields(content) if getattr(content, f.name) is None}
    return out


def _absent_factor(where: str, key: str, spec: Any, datasheet: Datasheet) -> Factor:
    """A factor on a key the datasheet leaves out: its if_absent band."""
    band = spec.get("if_absent")
    if band is None:
        raise FactorError(f"{where}: the datasheet leaves this optional key out, so a band relative to its value "
                          "has nothing to scale; give the key a value in the datasheet, or the factor an "
                          "if_absent = {low, high, start} band")
    if not isinstance(band, Mapping) or sorted(band) != sorted(_IF_ABSENT_FIELDS):
        raise FactorError(f"{where}: if_absent must be a table of exactly {', '.join(_IF_ABSENT_FIELDS)}, "
                          f"got {band!r}")
    for name in _IF_ABSENT_FIELDS:
        v = band[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise FactorError(f"{where}: if_absent.{name} must be a finite number, got {v!r}")
    try:
        factor = Factor(key=key, low=float(band["low"]), high=float(band["high"]), levels=spec.get("levels", 3),
                        log_scale=spec.get("log_scale", False), start=float(band["start"]))
    except FactorError as exc:
        raise FactorError(f"{where}: if_absent: {exc}") from None
    problem = _range_problem(datasheet, factor)
    if problem:
        raise FactorError(f"{where}: {problem}")
    return factor


def starting_values(datasheet: Datasheet, factors) -> dict[str, Any]:
    """The datasheet's flat values, with each factor on a key it leaves out
    at the factor's start: where the calibration's initial run stands."""
    values = flat_values(datasheet)
    for f in factors:
        if f.key not in values and f.start is not None:
            values[f.key] = f.start
    return values


def load_factors(path: str | Path, datasheet: Datasheet) -> tuple[Factor, ...]:
    """Factors from a TOML file, relative ranges resolved against ``datasheet``."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            table = tomllib.load(fh)
    except OSError as exc:
        raise FactorError(f"{path}: cannot read factor file: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise FactorError(f"{path}: not valid TOML: {exc}") from None
    return factors_from_mapping(table, datasheet, source=str(path))


def _largest_valid(datasheet: Datasheet, key: str, ballpark: float, end: float) -> float:
    """The value nearest ``end`` on the way from the (valid) ballpark that the
    datasheet's rules still accept (e.g. a centre of mass inside the grab)."""
    from grabtwin.io.datasheet import DatasheetError, with_values

    try:
        with_values(datasheet, {key: end})
        return end
    except DatasheetError:
        pass
    good, bad = ballpark, end
    for _ in range(40):  # bisection to ~1e-12 of the band
        mid = 0.5 * (good + bad)
        try:
            with_values(datasheet, {key: mid})
            good = mid
        except DatasheetError:
            bad = mid
    return good


def default_factors(datasheet: Datasheet) -> tuple[Factor, ...]:
    """The packaged bands around the ballpark (default_factors.toml) for the
    uncertain parameters. A default band is for any machine, so where one of
    its ends breaks a rule of this machine's datasheet (a centre of mass below
    the grab's bottom, say) the band stops at the last valid value instead of
    failing; a user's factor file is taken as written and refused instead."""
    from grabtwin.io.datasheet import flat_values

    resource = resources.files("grabtwin.calibrate").joinpath(DEFAULT_FACTORS_RESOURCE)
    table = tomllib.loads(resource.read_text(encoding="utf-8"))
    values = flat_values(datasheet)
    for key, spec in table.get("factors", {}).items():
        if spec.get("relative") and key in values:  # a key left out takes its if_absent band as written
            base = float(values[key])
            low, high = (_largest_valid(datasheet, key, base, spec[end] * base) for end in ("low", "high"))
            table["factors"][key] = {**spec, "low": low, "high": high, "relative": False}
    return factors_from_mapping(table, datasheet, source=f"grabtwin/calibrate/{DEFAULT_FACTORS_RESOURCE}")


def factor_values(factors: tuple[Factor, ...] | list[Factor], unit: Any) -> dict[str, float]:
    """Parameter dict {key: value} at normalised coordinates ``unit`` (one per factor)."""
    unit = list(unit)
    if len(unit) != len(factors):
        raise ValueError(f"{len(unit)} normalised coordinates for {len(factors)} factors")
    return {f.key: f.from_unit(u) for f, u in zip(factors, unit)}
