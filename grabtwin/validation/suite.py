"""Run the validation cases and report them: table, JSON, Markdown.

The report's table has one row per checked quantity: case, reference, the
value each engine produced, their errors (relative, or absolute where the
reference is zero), the tolerance and pass/fail. The Markdown adds each
case's reference, its source and why its tolerance is what it is.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from grabtwin.backends.base import SimulationDiverged
from grabtwin.fmu_bridge import FmuError
from grabtwin.twin.machine import BACKENDS
from grabtwin.validation.cases import (
    CASE_NAMES,
    CASES,
    Case,
    CaseContext,
    Row,
    case,
    sample_datasheet,
)

BACKEND_LABEL = {"pybullet": "PyBullet", "mujoco": "MuJoCo"}


@dataclass(frozen=True)
class CaseResult:
    case: Case
    rows: tuple[Row, ...]
    wall_time_s: float
    error: str | None = None  # the run did not finish (a diverged engine, an FMU that failed)

    @property
    def passed(self) -> bool:
        return self.error is None and all(r.passed for r in self.rows)


@dataclass(frozen=True)
class SuiteResult:
    backends: tuple[str, ...]
    cases: tuple[CaseResult, ...]
    wall_time_s: float

    @property
    def rows(self) -> list[Row]:
        return [r for c in self.cases for r in c.rows]

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.cases)

    @property
    def failures(self) -> list[Row]:
        return [r for r in self.rows if not r.passed]

    @property
    def errors(self) -> list[CaseResult]:
        return [c for c in self.cases if c.error is not None]


def run_suite(names: Sequence[str] | None = None, *, backends: Sequence[str] = BACKENDS,
              fmu_cache_dir: Path | None = None,
              progress: Callable[[CaseResult], None] | None = None) -> SuiteResult:
    """Run the named cases (default: all, in registry order) on ``backends``."""
    selected = [case(n) for n in names] if names else list(CASES)
    for b in backends:
        if b not in BACKENDS:
            raise ValueError(f"unknown backend {b!r}; choose from {', '.join(BACKENDS)}")
    ctx = CaseContext(sample_datasheet(), tuple(backends), fmu_cache_dir)
    start = time.perf_counter()
    results = []
    for c in selected:
        t0 = time.perf_counter()
        try:
            rows, error = tuple(c.run(ctx)), None
        except (SimulationDiverged, FmuError) as exc:
            # The case has no result; the others still run and are reported.
            rows, error = (), f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
        result = CaseResult(c, rows, time.perf_counter() - t0, error)
        results.append(result)
        if progress is not None:
            progress(result)
    return SuiteResult(tuple(backends), tuple(results), time.perf_counter() - start)


# --- formatting --------------------------------------------------------------------


def _value(x: float, unit: str) -> str:
    if unit == "Pa":
        return f"{x / 1e5:.4f} bar"
    if unit == "1":
        return f"{x:.2e}"
    return f"{x:.7g} {unit}"


def _error(row: Row, backend: str) -> str:
    e = row.error(backend)
    return f"{e:+.1e}" if math.isfinite(e) else "n/a"


def _tolerance(row: Row) -> str:
    return f"{row.tolerance:.0e} abs" if row.absolute else f"{row.tolerance:.1e}"


def table_rows(result: SuiteResult) -> tuple[list[str], list[list[str]]]:
    names = [BACKEND_LABEL.get(b, b) for b in result.backends]
    head = ["case", "quantity", "reference", *names, *(f"error {n}" for n in names), "tolerance", "pass"]
    body = []
    for c in result.cases:
        if c.error is not None:
            n = len(result.backends)
            body.append([c.case.name, "did not finish", "-", *["-"] * (2 * n), f"{c.case.tolerance:.1e}", "NO"])
    for r in result.rows:
        body.append([
            f"{r.case}: {r.label}", r.quantity, _value(r.reference, r.unit),
            *(_value(r.measured[b], r.unit) for b in result.backends),
            *(_error(r, b) for b in result.backends),
            _tolerance(r), "yes" if r.passed else "NO",
        ])
    return head, body


def format_table(result: SuiteResult) -> str:
    head, body = table_rows(result)
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(x.ljust(w) for x, w in zip(row, widths)) for row in body]
    return "\n".join(lines)


def markdown(result: SuiteResult) -> str:
    head, body = table_rows(result)
    if result.passed:
        verdict = "all checks passed"
    else:
        verdict = f"{len(result.failures)} check(s) and {len(result.errors)} case run(s) FAILED"
    out = ["# grabtwin validation report", "",
           (f"{verdict}; {len(result.rows)} checks in {len(result.cases)} cases on "
            f"{', '.join(BACKEND_LABEL.get(b, b) for b in result.backends)}, {result.wall_time_s:.1f} s."),
           ("Errors are relative (measured / reference - 1) unless the tolerance says abs "
            "(measured - reference, where the reference is 0)."), "",
           "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in body]
    out += ["", "## Cases", ""]
    for c in result.cases:
        k = c.case
        out += [f"### {k.title} (`{k.name}`)", "", f"- Reference: {k.reference}.", f"- Source: {k.source}.",
                f"- Tolerance: {k.tolerance:g}; {k.tolerance_note}", f"- Run time: {c.wall_time_s:.1f} s.", ""]
        problems = [p for r in c.rows for p in r.problems] + ([c.error] if c.error else [])
        out += [f"- Problem: {p}" for p in problems]
        if problems:
            out.append("")
    return "\n".join(out) + "\n"


def to_json(result: SuiteResult) -> dict:
    def row(r: Row) -> dict:
        return {
            "case": r.case, "label": r.label, "quantity": r.quantity, "unit": r.unit,
            "reference": r.reference, "measured": dict(r.measured), "error": r.errors,
            "error_kind": "absolute" if r.absolute else "relative", "tolerance": r.tolerance,
            "passed": r.passed, "budget": dict(r.budget), "extra": dict(r.extra), "problems": list(r.problems),
        }

    return {
        "passed": result.passed,
        "backends": list(result.backends),
        "wall_time_s": result.wall_time_s,
        "cases": [
            {"name": c.case.name, "title": c.case.title, "reference": c.case.reference, "source": c.case.source,
             "tolerance": c.case.tolerance, "tolerance_note": c.case.tolerance_note, "passed": c.passed,
             "error": c.error, "wall_time_s": c.wall_time_s, "rows": [row(r) for r in c.rows]}
            for c in result.cases
        ],
    }


def finite_or_none(obj):
    """JSON has no NaN: a value that is not a number is written as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    return obj


def write_report(result: SuiteResult, out_dir: Path) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out_dir / "validation.json", out_dir / "validation.md"
    text = json.dumps(finite_or_none(to_json(result)), indent=2, allow_nan=False)
    json_path.write_text(text + "\n", encoding="utf-8")
    md_path.write_text(markdown(result), encoding="utf-8")
    return json_path, md_path


__all__ = ["CASE_NAMES", "CaseResult", "SuiteResult", "format_table", "markdown", "run_suite", "to_json",
           "write_report"]
