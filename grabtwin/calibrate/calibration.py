"""Calibration orchestration: ballpark reference, design of experiments, refinement, resume.

``run_calibration`` evaluates an objective (parameters -> FID) at

1. the datasheet's ballpark values (phase 'initial', the reference to beat),
2. every point of a design of experiments (phase 'doe'), in parallel through
   an executor,
3. the points a bounded Nelder-Mead (scipy's or optimistix's,
   ``refine_settings.refiner``) asks for, started from the best points so
   far (phase 'refine'),

and records every evaluation in a RunStore the moment it finishes. Rerunning
with the same store resumes: recorded evaluations are read back, never
executed again, and the refinement replays its trajectory from the recorded
values (it is deterministic), so an interrupted calibration ends with the
same result as an uninterrupted one.

The objective is a picklable callable ``objective(params) -> (fid, components)``
where ``params`` maps each factor key ("section.key") to a float, ``fid`` is
a finite float (higher is better) and ``components`` is JSON-able (per-log or
per-signal parts of the FID, for reports). It runs in worker processes; it
should carry paths/settings rather than loaded data (it is pickled to each
worker once and may cache what it loads in its own attributes there).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from grabtwin.calibrate.design import design_points
from grabtwin.calibrate.executors import Executor, LocalProcessExecutor
from grabtwin.calibrate.factors import Factor, factor_values
from grabtwin.calibrate.refine import RefineSettings, StartOutcome, refine, split_budget
from grabtwin.calibrate.store import (
    RunRecord,
    RunStore,
    StoreError,
    canonical_json,
    param_hash,
)

__all__ = [
    "FAILED_COST",
    "CalibrationError",
    "CalibrationOutcome",
    "Progress",
    "calibration_key",
    "file_sha256",
    "run_calibration",
]

# Cost (1 - FID) given to the optimiser for a failed evaluation. Nelder-Mead
# only compares costs, so any value above every real cost (FID > -999) makes
# a failed point the worst vertex, and the simplex moves away from it.
FAILED_COST = 1.0e3
DEFAULT_REFINE_SETTINGS = RefineSettings()
_PHASE_ORDER = {"initial": 0, "doe": 1, "refine": 2}


class CalibrationError(RuntimeError):
    """The calibration cannot produce a result (e.g. every evaluation failed)."""


@dataclass(frozen=True)
class Progress:
    """Reported after each recorded evaluation."""

    phase: str
    done: int  # evaluations of this phase in the store, resumed ones included
    total: int  # planned evaluations of this phase (refine: the budget, an upper bound)
    run: RunRecord
    best_fid: float | None  # best ok FID in the store so far


@dataclass(frozen=True)
class CalibrationOutcome:
    best_parameters: dict[str, float]
    best_fid: float
    best_phase: str
    best_run_index: int
    best_components: Any
    initial_parameters: dict[str, float]
    initial_fid: float | None  # None when the objective failed at the ballpark values
    doe_best_fid: float | None
    runs_done: int  # evaluations in the store, all phases, failed ones included
    runs_failed: int
    doe_runs: int
    refine_runs: int
    refine_starts: tuple[StartOutcome, ...]
    # How much of the work this call did itself; differs between an
    # interrupted-and-resumed and an uninterrupted calibration, so not compared.
    executed_now: int = field(compare=False)


# --- the work unit shipped to executors ---------------------------------------
@dataclass(frozen=True)
class _Task:
    phase: str
    run_index: int
    parameters: dict[str, float]


@dataclass(frozen=True)
class _Result:
    status: str
    fid: float | None
    components: Any
    error: str | None
    wall_time_s: float


class _Evaluate:
    """Picklable wrapper: runs the objective on a task, never raises for an objective error."""

    def __init__(self, objective: Callable[[dict[str, float]], tuple[float, Any]]) -> None:
        self.objective = objective

    def __call__(self, task: _Task) -> _Result:
        t0 = time.perf_counter()
        try:
            out = self.objective(dict(task.parameters))
            if not (isinstance(out, tuple) and len(out) == 2):
                raise TypeError(f"objective must return (fid, components), got {type(out).__name__}")
            fid, components = out
            fid = float(fid)
            if not math.isfinite(fid):
                raise ValueError(f"objective returned a non-finite FID {fid!r}")
            json.dumps(components)  # fail here, as this run's error, not later in the store
            return _Result("ok", fid, components, None, time.perf_counter() - t0)
        except Exception:
            return _Result("failed", None, None, traceback.format_exc(), time.perf_counter() - t0)


def _record(store: RunStore, task: _Task, result: Any) -> RunRecord:
    if isinstance(result, _Result):
        return store.record(
            task.phase,
            task.run_index,
            task.parameters,
            status=result.status,
            fid=result.fid,
            components=result.components,
            error=result.error,
            wall_time_s=result.wall_time_s,
        )
    # The executor itself failed on this item (worker died, result not transferable).
    error = f"{type(result).__name__}: {result}" if isinstance(result, BaseException) else repr(result)
    return store.record(task.phase, task.run_index, task.parameters, status="failed", error=error)


def _cost(rec: RunRecord) -> float:
    return 1.0 - rec.fid if rec.status == "ok" and rec.fid is not None else FAILED_COST


# --- keys ---------------------------------------------------------------------
def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def calibration_key(
    *,
    datasheet_values: Mapping[str, Any],
    log_files: Iterable[str | Path],
    factors: Sequence[Factor],
    design: str,
    runs: int | None,
    seed: int,
    backend: str,
    hydraulics_mode: str,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The RunStore key of a calibration: everything that determines its results.

    Logs enter by content hash (a renamed file is the same log, an edited one
    is not); ``extra`` is for anything else the objective depends on (FID
    weights, simulator step, code version ...).
    """
    return {
        "datasheet": {k: datasheet_values[k] for k in sorted(datasheet_values)},
        "logs": sorted(file_sha256(p) for p in log_files),
        "factors": [_factor_doc(f) for f in factors],
        "design": {"kind": design, "runs": runs, "seed": seed},
        "backend": backend,
        "hydraulics_mode": hydraulics_mode,
        "extra": dict(extra or {}),
    }


def _factor_doc(f: Factor) -> dict[str, Any]:
    """A factor as the keys hold it; ``start`` only where it is set, so that
    the stores of factors without one keep the keys they were made with."""
    doc = asdict(f)
    if doc["start"] is None:
        del doc["start"]
    return doc


def _design_signature(factors: Sequence[Factor], design: str, runs: int | None, seed: int,
                      initial: Mapping[str, float]) -> str:
    # Stored in the run store so that a caller whose key forgot the design
    # still cannot resume one design's runs as another's.
    doc = {"factors": [_factor_doc(f) for f in factors], "design": design, "runs": runs, "seed": seed,
           "initial": dict(initial)}
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()


# --- orchestration ------------------------------------------------------------
class _RefineEvaluator:
    """batch_cost for refine(): store cache first, then the executor for what is new."""

    def __init__(self, factors, store, executor, evaluate, on_record) -> None:
        self.factors = factors
        self.store = store
        self.executor = executor
        self.evaluate = evaluate
        self.on_record = on_record
        self.known: dict[str, RunRecord] = {}
        for rec in store.completed_runs():  # first record of a point wins (phase order)
            self.known.setdefault(rec.param_hash, rec)
        self.taken = {r.run_index for r in store.completed_runs("refine")}
        # The j-th distinct new point of the (deterministic) refinement gets run
        # index j, so a resumed refinement numbers its runs like an
        # uninterrupted one. Only a nondeterministic objective can make j
        # collide with a stored index; the run then takes the next free one.
        self.counted: set[str] = {r.param_hash for r in store.completed_runs() if r.phase != "refine"}
        self.counter = 0

    def _index(self) -> int:
        j = self.counter
        self.counter += 1
        if j in self.taken:
            j = max(self.taken) + 1
        self.taken.add(j)
        return j

    def __call__(self, points: list[np.ndarray]) -> list[float]:
        params = [factor_values(self.factors, u) for u in points]
        hashes = [param_hash(p) for p in params]
        tasks: dict[str, _Task] = {}
        for p, h in zip(params, hashes):
            if h in self.counted:
                continue
            self.counted.add(h)
            if h in self.known:  # evaluated before the interruption
                self.counter += 1
            else:
                tasks[h] = _Task("refine", self._index(), p)
        for task, result in self.executor.map_unordered(self.evaluate, list(tasks.values())):
            rec = _record(self.store, task, result)
            self.known[rec.param_hash] = rec
            self.on_record(rec)
        return [_cost(self.known[h]) for h in hashes]


def _refine_starts(store: RunStore, factors: Sequence[Factor], n: int) -> list[RunRecord]:
    """The n best ok points of the initial and DOE phases, distinct, inside the factor bounds."""
    candidates = [
        r
        for r in store.completed_runs()
        if r.phase in ("initial", "doe")
        and r.status == "ok"
        and all(f.contains(r.parameters[f.key]) for f in factors)
    ]
    candidates.sort(key=lambda r: (-r.fid, _PHASE_ORDER[r.phase], r.run_index))
    chosen: list[RunRecord] = []
    seen: set[str] = set()
    for r in candidates:
        if r.param_hash not in seen:
            chosen.append(r)
            seen.add(r.param_hash)
        if len(chosen) == n:
            break
    return chosen


def _claim_refiner(store: RunStore, refiner: str) -> None:
    """Record which refiner makes the store's refinement runs; refuse another one once there are some.

    A refinement resumes by replaying its trajectory from the stored costs;
    another refiner's trajectory would mix its runs with the stored ones and
    end unlike an uninterrupted calibration with either. The design runs do
    not depend on the refiner, so it is not in the store key: switching
    refiner before the refinement has started costs nothing.
    """
    stored = store.get_meta("refiner")
    if stored is not None and stored != refiner and store.count("refine") > 0:
        raise StoreError(
            f"{store.path}: run store holds {store.count('refine')} refinement run(s) of the {stored} refiner, "
            f"not {refiner}; resume with refiner {stored}."
        )
    store.set_meta("refiner", refiner)


def run_calibration(
    objective: Callable[[dict[str, float]], tuple[float, Any]],
    factors: Sequence[Factor],
    base_values: Mapping[str, Any],
    *,
    store: RunStore,
    design: str = "lhs",
    runs: int | None = None,
    seed: int = 0,
    executor: Executor | None = None,
    refine_evaluations: int = 0,
    refine_starts: int = 2,
    refine_settings: RefineSettings = DEFAULT_REFINE_SETTINGS,
    progress: Callable[[Progress], None] | None = None,
) -> CalibrationOutcome:
    """Run (or resume) a calibration; see the module docstring.

    ``base_values``: the datasheet's flat values ("section.key" -> value), at
    least every factor key; the initial FID is taken there. ``design``:
    'lhs' (``runs`` points, ``seed``) or 'full' (full factorial, ``runs`` None).
    ``executor``: default in-process. ``refine_evaluations``: budget of new
    evaluations of the refinement (0: no refinement), split over
    ``refine_starts`` starts from the best points so far;
    ``refine_settings.refiner`` picks scipy's or optimistix's Nelder-Mead
    (a StoreError if the store's refinement runs are the other one's).
    """
    factors = tuple(factors)
    if not factors:
        raise ValueError("run_calibration needs at least one factor")
    missing = [f.key for f in factors if f.key not in base_values]
    if missing:
        raise ValueError(f"base_values lack the factor key(s) {missing}")
    if isinstance(refine_evaluations, bool) or not isinstance(refine_evaluations, int) or refine_evaluations < 0:
        raise ValueError(f"refine_evaluations must be an integer >= 0, got {refine_evaluations!r}")
    if isinstance(refine_starts, bool) or not isinstance(refine_starts, int) or refine_starts < 1:
        raise ValueError(f"refine_starts must be an integer >= 1, got {refine_starts!r}")
    executor = executor if executor is not None else LocalProcessExecutor(1)
    initial = {f.key: float(base_values[f.key]) for f in factors}
    points = design_points(design, factors, runs, seed)

    signature = _design_signature(factors, design, runs, seed, initial)
    stored_signature = store.get_meta("design_signature")
    if stored_signature is None:
        store.set_meta("design_signature", signature)
    elif stored_signature != signature:
        raise StoreError(
            f"{store.path}: run store holds another design (factors, design kind, runs, seed or ballpark "
            "differ) under the same calibration key; the key should include them. Refusing to mix designs."
        )
    stored_doe = {r.run_index: r for r in store.completed_runs("doe")}
    for i, rec in stored_doe.items():
        if i >= len(points) or rec.param_hash != param_hash(points[i]):
            raise StoreError(f"{store.path}: stored DOE run {i} is not point {i} of this design; refusing to mix designs")

    evaluate = _Evaluate(objective)
    executed = 0
    totals = {"initial": 1, "doe": len(points), "refine": refine_evaluations}
    best_fid: list[float | None] = [max((r.fid for r in store.best(1)), default=None)]

    def on_record(rec: RunRecord) -> None:
        nonlocal executed
        executed += 1
        if rec.status == "ok" and (best_fid[0] is None or rec.fid > best_fid[0]):
            best_fid[0] = rec.fid
        if progress is not None:
            progress(Progress(rec.phase, store.count(rec.phase), totals[rec.phase], rec, best_fid[0]))

    # Initial point and design in one parallel batch.
    tasks = [] if store.get("initial", 0) is not None else [_Task("initial", 0, initial)]
    tasks += [_Task("doe", i, p) for i, p in enumerate(points) if i not in stored_doe]
    for task, result in executor.map_unordered(evaluate, tasks):
        on_record(_record(store, task, result))

    start_outcomes: list[StartOutcome] = []
    if refine_evaluations > 0:
        _claim_refiner(store, refine_settings.refiner)
        start_runs = _refine_starts(store, factors, refine_starts)
        if start_runs:
            starts = [([f.to_unit(r.parameters[f.key]) for f in factors], _cost(r)) for r in start_runs]
            evaluator = _RefineEvaluator(factors, store, executor, evaluate, on_record)
            start_outcomes = refine(evaluator, starts, split_budget(refine_evaluations, len(starts)), refine_settings)

    best = store.best(1)
    if not best:
        first = store.completed_runs()
        detail = first[0].error.strip().splitlines()[-1] if first and first[0].error else "no runs"
        raise CalibrationError(f"{store.path}: all {len(first)} evaluations failed; first error: {detail}")
    initial_rec = store.get("initial", 0)
    doe_best = store.best(1, "doe")
    return CalibrationOutcome(
        best_parameters=best[0].parameters,
        best_fid=float(best[0].fid),
        best_phase=best[0].phase,
        best_run_index=best[0].run_index,
        best_components=best[0].components,
        initial_parameters=initial,
        initial_fid=initial_rec.fid if initial_rec is not None and initial_rec.status == "ok" else None,
        doe_best_fid=doe_best[0].fid if doe_best else None,
        runs_done=store.count(),
        runs_failed=store.count(status="failed"),
        doe_runs=store.count("doe"),
        refine_runs=store.count("refine"),
        refine_starts=tuple(start_outcomes),
        executed_now=executed,
    )
