"""``grabtwin.compare(...)`` and ``grabtwin.validate(...)``: the backend
cross-check of a log (grabtwin.validation.compare) and the validation suite
against closed forms (grabtwin.validation.suite), as functions returning
typed results. ``grabtwin compare`` and ``grabtwin validate``
(grabtwin.validation.commands) are these functions behind argparse.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from grabtwin.io.datasheet import Datasheet
    from grabtwin.io.machine_log import MachineLog
    from grabtwin.twin.replay import ReplayResult
    from grabtwin.validation.cases import Row
    from grabtwin.validation.compare import Comparison
    from grabtwin.validation.suite import CaseResult, SuiteResult

__all__ = [
    "DEFAULT_TOLERANCE",
    "CompareResult",
    "ValidationResult",
    "compare",
    "validate",
]

DEFAULT_TOLERANCE = 0.01  # grabtwin.validation.compare.DEFAULT_TOLERANCE


@dataclass(frozen=True)
class CompareResult:
    """One log replayed on both engines, their components compared.

    ``comparison``: grabtwin.validation.compare.Comparison; ``replays``: the
    ReplayResult of each backend; ``data``: the content of compare.json;
    ``json_path``/``plot_path``: compare.json and spectra.png (None when no
    ``out`` was given)."""

    comparison: Comparison
    replays: Mapping[str, ReplayResult]
    data: dict[str, Any]
    out_dir: Path | None
    json_path: Path | None
    plot_path: Path | None

    @property
    def passed(self) -> bool:
        return self.comparison.passed

    @property
    def failures(self) -> list[str]:
        return self.comparison.failures

    @property
    def max_frequency_deviation(self) -> float:
        return self.comparison.max_frequency_deviation

    def table(self) -> str:
        """The comparison table, as ``grabtwin compare`` prints it."""
        from grabtwin.validation.compare import format_table

        return format_table(self.comparison)


@dataclass(frozen=True)
class ValidationResult:
    """The validation suite's outcome. ``suite``: grabtwin.validation.suite.SuiteResult;
    ``data``: the content of validation.json; the report files are None when
    no ``out`` was given."""

    suite: SuiteResult
    data: dict[str, Any]
    out_dir: Path | None
    json_path: Path | None
    markdown_path: Path | None

    @property
    def passed(self) -> bool:
        return self.suite.passed

    @property
    def rows(self) -> list[Row]:
        return self.suite.rows

    @property
    def failures(self) -> list[Row]:
        return self.suite.failures

    @property
    def errors(self) -> list[CaseResult]:
        return self.suite.errors

    def table(self) -> str:
        """The results table, as ``grabtwin validate`` prints it."""
        from grabtwin.validation.suite import format_table

        return format_table(self.suite)


def _datasheet(value):
    from grabtwin.io.datasheet import Datasheet, load_datasheet

    return (value, value.source) if isinstance(value, Datasheet) else (load_datasheet(value), str(value))


def _log(value):
    from grabtwin.io.machine_log import MachineLog, read_log

    return (value, value.source) if isinstance(value, MachineLog) else (read_log(value), str(value))


def compare(
    datasheet: str | Path | Datasheet,
    log: str | Path | MachineLog,
    out: str | Path | None = None,
    *,
    hydraulics: str = "none",
    slew_mapping: str | Path | None = None,
    luff_mapping: str | Path | None = None,
    segments: int | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    option_style: Literal["python", "cli"] = "python",
) -> CompareResult:
    """Replay ``log`` (a path or a MachineLog) on PyBullet and MuJoCo from
    the same URDF of ``datasheet`` (a path or a Datasheet) and compare the
    oscillation components over the recording's free segment; with ``out``,
    write compare.json and spectra.png there. ``tolerance``: the largest
    relative frequency deviation of a matched component (0 < tolerance < 1).
    The result's ``passed`` is the verdict (``grabtwin compare`` exits 1
    when it is False). ``option_style``: how error messages name the
    arguments (Python keywords or the command's options).

    Raises ValueError (DatasheetError, LogError, ...) for bad input;
    SimulationDiverged / FmuError when a replay fails.
    """
    from grabtwin.calibrate.api import replay_options_for
    from grabtwin.validation.compare import run_compare, to_json, write_outputs

    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not (
            math.isfinite(tolerance) and 0.0 < tolerance < 1.0):
        name = "--tolerance" if option_style == "cli" else "tolerance"
        raise ValueError(f"{name} must be a relative deviation between 0 and 1, e.g. 0.01 (got {tolerance!r})")
    options = replay_options_for("pybullet", hydraulics, slew_mapping, luff_mapping, segments, option_style)
    ds, ds_label = _datasheet(datasheet)
    recording, log_label = _log(log)
    run = run_compare(ds, recording, options, tolerance=float(tolerance))
    json_path = png_path = None
    out_dir = None if out is None else Path(out)
    if out_dir is not None:
        json_path, png_path = write_outputs(run, out_dir, datasheet=ds_label, log=log_label)
    return CompareResult(
        comparison=run.comparison, replays=run.replays,
        data=to_json(run.comparison, datasheet=ds_label, log=log_label),
        out_dir=out_dir, json_path=json_path, plot_path=png_path,
    )


def validate(
    out: str | Path | None = None,
    *,
    cases: Sequence[str] | None = None,
    backends: Sequence[str] | None = None,
    progress: Callable[[CaseResult], None] | None = None,
) -> ValidationResult:
    """Run the validation cases (default: all; names in
    grabtwin.validation.cases.CASE_NAMES) on ``backends`` (default both);
    with ``out``, write validation.json and validation.md there.
    ``progress`` gets each case's CaseResult as it finishes. A case whose
    run fails (diverged, FMU error) is reported in the result, not raised.
    """
    from grabtwin.twin.machine import BACKENDS
    from grabtwin.validation.suite import finite_or_none, run_suite, to_json, write_report

    if isinstance(cases, str):
        cases = [cases]
    suite = run_suite(list(cases) if cases else None, backends=tuple(backends or BACKENDS), progress=progress)
    json_path = md_path = None
    out_dir = None if out is None else Path(out)
    if out_dir is not None:
        json_path, md_path = write_report(suite, out_dir)
    return ValidationResult(suite=suite, data=finite_or_none(to_json(suite)), out_dir=out_dir,
                            json_path=json_path, markdown_path=md_path)
