"""``grabtwin.calibrate(...)``: calibrate the twin's datasheet against recorded logs.

A design of experiments over the factors (default: the packaged bands of
grabtwin/calibrate/default_factors.toml), then a bounded Nelder-Mead
refinement from the best design points (``refiner``: scipy's, the default,
or optimistix's; BENCHMARKS.md compares them), every evaluation recorded in
``out/runs.sqlite`` as it finishes. Calling it again with the same inputs
resumes from the store; a call whose inputs differ (datasheet, logs,
factors, design, replay settings) is refused unless ``fresh=True`` discards
the store.

Outputs in ``out``: calibrated.toml (datasheet format), result.json,
spectra_<log>.png (recorded vs simulated spectra, initial and calibrated),
fid_design.png (FID by run and against each factor), runs.sqlite.

Default sizes: the Latin hypercube has 10 points per factor (the common
n = 10 d rule for space-filling designs, Loeppky, Sacks & Welch,
Technometrics 2009) and the refinement 10 evaluations per factor, split over
two starts. ``grabtwin calibrate`` (grabtwin.calibrate.command) is this
function behind argparse.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from grabtwin.calibrate.calibration import Progress
    from grabtwin.calibrate.factors import Factor
    from grabtwin.io.datasheet import Datasheet
    from grabtwin.twin.replay import ReplayOptions

__all__ = [
    "DEFAULT_REFINE_PER_FACTOR",
    "DEFAULT_RUNS_PER_FACTOR",
    "DESIGNS",
    "MAX_FACTORIAL_RUNS",
    "OBJECTIVE_VERSION",
    "REFINE_STARTS",
    "CalibrateInputError",
    "CalibrationInterrupted",
    "CalibrationPlan",
    "CalibrationResult",
    "calibrate",
    "replay_options_for",
    "resolve_factors",
]

DEFAULT_RUNS_PER_FACTOR = 10
DEFAULT_REFINE_PER_FACTOR = 10
REFINE_STARTS = 2
# A two-level full factorial of the ten default factors; three levels would be
# 59 049 replays (days). Above this the call refuses and says what to do.
MAX_FACTORIAL_RUNS = 1024
# Part of the run store key: bump when the objective's meaning changes (signals,
# weighting, combination over logs) so that an old store is not resumed.
OBJECTIVE_VERSION = 2  # 2: the components carry amplitudes, damping and the swing figures
DEFAULT_OBJECTIVE = "fid"

DESIGNS = {"lhs": "lhs", "factorial": "full"}
OptionStyle = Literal["python", "cli"]


class CalibrateInputError(ValueError):
    """A bad argument or input file (``grabtwin calibrate``: exit status 2, one line)."""


class CalibrationInterrupted(KeyboardInterrupt):
    """Ctrl-C during the runs; ``store`` keeps the finished ones (call again to resume)."""

    def __init__(self, store: Path) -> None:
        super().__init__(f"{store} keeps the finished runs; call again with the same inputs to resume")
        self.store = store


@dataclass(frozen=True)
class CalibrationPlan:
    """What a calibration is about to do; given to ``on_start`` before the first run."""

    factors: tuple[Factor, ...]  # calibrated
    dropped_factors: tuple[Factor, ...]  # left at the datasheet value: cannot change the FID in this mode
    logs: tuple[str, ...]  # names of the recorded logs
    backend: str
    hydraulics: str
    design: str  # lhs | factorial
    design_runs: int  # without the initial (ballpark) run
    refine_budget: int
    executor: str  # "2 workers", "dask scheduler tcp://..."
    resumed_runs: int  # found in the store, not run again
    refiner: str = "scipy"  # grabtwin.calibrate.refine.REFINERS
    objective: str = DEFAULT_OBJECTIVE  # "fid", "fid+gain", ...: what the runs' value (and the bar's "best") is

    def describe(self) -> str:
        """One line, as ``grabtwin calibrate`` prints it."""
        return (f"calibrating {len(self.factors)} factor(s) against {len(self.logs)} log(s) "
                f"({', '.join(self.logs)}): {self.backend}, hydraulics {self.hydraulics}, "
                f"{self.design} {self.design_runs} runs + refinement {self.refine_budget} ({self.refiner}), "
                f"objective {self.objective}, {self.executor}"
                + (f"; resuming {self.resumed_runs} stored run(s)" if self.resumed_runs else ""))


@dataclass(frozen=True)
class CalibrationResult:
    """A finished calibration. ``result`` is the content of result.json."""

    out_dir: Path
    datasheet_path: Path  # out_dir / calibrated.toml
    datasheet: Datasheet  # the calibrated machine
    parameters: dict[str, float]  # calibrated factor values, "section.key" -> value
    initial_parameters: dict[str, float]  # the ballpark datasheet's values of the same keys
    fid: float
    fid_initial: float | None  # None when the replay at the ballpark values failed
    result: dict[str, Any]
    factors: tuple[Factor, ...]
    dropped_factors: tuple[Factor, ...]

    @property
    def result_path(self) -> Path:
        return self.out_dir / "result.json"

    @property
    def store_path(self) -> Path:
        return self.out_dir / "runs.sqlite"

    def summary(self) -> str:
        """FIDs, the frequency table, the parameters, notes and files, as the command prints them."""
        from grabtwin.calibrate.report import summary_text

        return summary_text(self.result, self.factors)


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _name(keyword: str, style: OptionStyle) -> str:
    return f"--{keyword.replace('_', '-')}" if style == "cli" else keyword


# --- inputs ---------------------------------------------------------------------
def _check_count(name: str, value: int | None, minimum: int) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
        raise CalibrateInputError(f"{name} must be an integer (got {value!r})")
    if value is not None and value < minimum:
        raise CalibrateInputError(f"{name} must be >= {minimum} (got {value})")


def resolve_factors(datasheet, factors_path: Path | None, hydraulics: str, levels: int | None,
                    *, style: OptionStyle = "python", fmus=None, terms: tuple[str, ...] = ("fid",)):
    """(factors, dropped): the calibration factors for this replay mode and
    objective ``terms``.

    Factors that the replay cannot see (hydraulic-only keys with ideal
    drives, keys the mapped FMUs ``fmus`` do not read, the carriage's with
    an ideal slew drive where only the FID is scored and the slew ring
    slides) are dropped, from the defaults and from a factor file alike (the
    plan says which): their "calibrated" values would be whatever the best
    design point happened to draw. A file left with no factor is an error.
    """
    from grabtwin.calibrate.factors import default_factors, load_factors
    from grabtwin.calibrate.objective import factors_unused_by

    source = str(factors_path) if factors_path is not None else "grabtwin/calibrate/default_factors.toml"
    given = load_factors(factors_path, datasheet) if factors_path is not None else default_factors(datasheet)
    sticking = datasheet.upper_carriage.slew_friction_stiffness_nm_rad is not None
    dropped = factors_unused_by(given, hydraulics, fmus, terms, sticking)
    factors = tuple(f for f in given if f not in dropped)
    if not factors:
        mode = _name("hydraulics", style)
        raise CalibrateInputError(
            f"{source}: every factor ({', '.join(f.key for f in given)}) cannot change the fidelity "
            f"with {mode} {hydraulics} (read only by the hydraulic FMUs, or the carriage with an ideal slew "
            f"drive); use {mode} full or other factors"
        )
    if levels is not None:
        factors = tuple(dataclasses.replace(f, levels=levels) for f in factors)
    return factors, dropped


def _design_size(design: str, factors, runs: int | None, levels: int | None, style: OptionStyle) -> int | None:
    """The Latin hypercube's run count (None for a factorial, whose size the levels give)."""
    n = lambda k: _name(k, style)  # noqa: E731
    if design == "factorial":
        if runs is not None:
            raise CalibrateInputError(
                f"{n('runs')} sets the size of a Latin hypercube; a factorial has levels^factors runs "
                f"(use {n('levels')})"
            )
        count = math.prod(f.levels for f in factors)
        if count > MAX_FACTORIAL_RUNS:
            per = sorted({f.levels for f in factors})
            raise CalibrateInputError(
                f"a full factorial of {len(factors)} factors at {'/'.join(map(str, per))} levels has {count} runs, "
                f"more than {MAX_FACTORIAL_RUNS}; use {n('levels')} 2 ({2 ** len(factors)} runs), fewer factors "
                f"({n('factors')}) or {n('design')} lhs"
            )
        return None
    if levels is not None:
        raise CalibrateInputError(
            f"{n('levels')} applies to {n('design')} factorial only (a Latin hypercube has {n('runs')} points)")
    return runs if runs is not None else DEFAULT_RUNS_PER_FACTOR * len(factors)


def _file_sha256(path: Path | None) -> str | None:
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _store_key(datasheet, log_paths, factors, design, runs, seed, options, objective):
    from grabtwin.calibrate.calibration import calibration_key
    from grabtwin.io.datasheet import flat_values

    extra = {
        "objective_version": OBJECTIVE_VERSION,
        "signals": list(objective.signals),
        "swing_band_hz": None if objective.swing_band_hz is None else list(objective.swing_band_hz),
        "terms": list(objective.terms),
        "timestep_s": options.timestep_s,
        "tracking_bandwidth_hz": options.tracking_bandwidth_hz,
        "model": dataclasses.asdict(options.model),
        "fmu_mappings": {"slew": _file_sha256(options.fmus.slew), "luff": _file_sha256(options.fmus.luff)},
    }
    return calibration_key(
        datasheet_values=flat_values(datasheet), log_files=log_paths, factors=factors, design=DESIGNS[design],
        runs=runs, seed=seed, backend=options.backend, hydraulics_mode=options.hydraulics, extra=extra,
    )


def objective_terms(objective: str, name: str = "objective") -> tuple[str, ...]:
    """``"fid+gain+decay"`` -> ("fid", "gain", "decay"): the terms the calibration maximises the mean of.
    FID is always among them: it stays the design's metric, the others are added to it."""
    from grabtwin.calibrate.objective import OBJECTIVE_TERMS

    terms = tuple(objective.split("+")) if isinstance(objective, str) else ()
    if not terms or terms[0] != "fid" or any(t not in OBJECTIVE_TERMS for t in terms) or len(set(terms)) != len(terms):
        raise CalibrateInputError(
            f"{name} must be fid, optionally with +gain and/or +decay (fid+gain, fid+decay, fid+gain+decay), "
            f"got {objective!r}")
    return terms


def _refine_settings(refiner: str | None, style: OptionStyle):
    """RefineSettings for the chosen refiner; the optimistix one is imported here, so that a
    missing jax/optimistix is an input error before the first run, not a failure after the design."""
    from grabtwin.calibrate.refine import DEFAULT_REFINER, REFINERS, RefineSettings

    name = DEFAULT_REFINER if refiner is None else refiner
    if name not in REFINERS:
        raise CalibrateInputError(f"{_name('refiner', style)} must be one of {', '.join(REFINERS)} (got {refiner!r})")
    if name == "optimistix":
        try:
            import grabtwin.calibrate.refine_optimistix  # noqa: F401
        except ImportError as exc:
            raise CalibrateInputError(f"{_name('refiner', style)} optimistix: {exc}") from None
    return RefineSettings(refiner=name)


def _executor(workers: int | None, scheduler: str | None, style: OptionStyle):
    from grabtwin.calibrate.executors import open_executor

    if scheduler is not None and workers is not None:
        raise CalibrateInputError(f"give {_name('workers', style)} or {_name('scheduler', style)}, not both "
                                  "(dask workers are the scheduler's)")
    return open_executor(workers if workers is not None else _default_workers(), scheduler,
                         option=lambda n: _name(n, style), bad_input=CalibrateInputError)


def replay_options_for(backend: str = "pybullet", hydraulics: str = "none", slew_mapping: str | Path | None = None,
                       luff_mapping: str | Path | None = None, segments: int | None = None,
                       style: OptionStyle = "python") -> ReplayOptions:
    """ReplayOptions from the replay settings the API functions share;
    CalibrateInputError (a ValueError) for an unknown backend and for an FMU
    mapping given for a drive that ``hydraulics`` leaves ideal (it would be
    ignored; grabtwin.cli_args.mapping_problem says why)."""
    from grabtwin.cli_args import mapping_problem
    from grabtwin.model.parameters import ModelOptions
    from grabtwin.twin.drives import FmuMappings
    from grabtwin.twin.machine import BACKENDS
    from grabtwin.twin.replay import ReplayOptions

    if backend not in BACKENDS:
        raise CalibrateInputError(f"{_name('backend', style)} must be one of {', '.join(BACKENDS)} (got {backend!r})")
    options = ReplayOptions(  # refuses an unknown hydraulics mode
        backend=backend, model=ModelOptions(segments=segments), hydraulics=hydraulics,
        fmus=FmuMappings(slew=None if slew_mapping is None else Path(slew_mapping),
                         luff=None if luff_mapping is None else Path(luff_mapping)),
    )
    problem = mapping_problem(hydraulics, slew_mapping, luff_mapping, cli=style == "cli")
    if problem is not None:
        raise CalibrateInputError(problem)
    return options


# --- progress -------------------------------------------------------------------
class _PhaseClock:
    """Counts and last times of the recorded evaluations by phase (for result.json's timing),
    then hands each one to the caller's progress callback and/or a tqdm bar."""

    def __init__(self, total: int, done: int, bar: bool, callback: Callable[[Progress], None] | None,
                 value_name: str = "FID") -> None:
        self.value_name = value_name
        self.count: dict[str, int] = {}
        self.last: dict[str, float] = {}
        self.callback = callback
        self.bar = None
        if bar:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, file=sys.stderr, unit="run", desc="calibrate",
                            dynamic_ncols=True, leave=True)

    def __call__(self, p) -> None:
        now = time.perf_counter()
        phase = "design" if p.phase in ("initial", "doe") else p.phase
        self.count[phase] = self.count.get(phase, 0) + 1
        self.last[phase] = now
        if self.bar is not None:
            self.bar.update(1)
            if p.best_fid is not None:
                self.bar.set_postfix_str(f"{p.phase}, best {self.value_name} {p.best_fid:.4f}", refresh=False)
        if self.callback is not None:
            self.callback(p)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _timing(clock: _PhaseClock, t0: float, wall: float, outcome, sim_s_per_run: float) -> dict[str, Any]:
    """Wall times of this call and the design's throughput (simulated s per wall s).

    Only evaluations executed by this call count (a resumed design did part
    of its work earlier); the design's wall time runs from the start of the
    calibration, worker start-up included, to its last result.
    """
    design_n = clock.count.get("design", 0)
    design_wall = clock.last["design"] - t0 if design_n else None
    refine_wall = clock.last["refine"] - clock.last.get("design", t0) if clock.count.get("refine") else None
    return {
        "wall_s": wall,
        "runs_executed_now": outcome.executed_now,
        "simulated_s_per_run": sim_s_per_run,
        "design_runs_executed_now": design_n,
        "design_wall_s": design_wall,
        "design_throughput_sim_s_per_wall_s": design_n * sim_s_per_run / design_wall if design_wall else None,
        "refine_runs_executed_now": clock.count.get("refine", 0),
        "refine_wall_s": refine_wall,
    }


# --- the function ---------------------------------------------------------------
def calibrate(
    datasheet: str | Path | Datasheet,
    logs: str | Path | Sequence[str | Path],
    out: str | Path,
    *,
    backend: str = "mujoco",
    hydraulics: str = "none",
    slew_mapping: str | Path | None = None,
    luff_mapping: str | Path | None = None,
    segments: int | None = None,
    design: str = "lhs",
    runs: int | None = None,
    levels: int | None = None,
    refine: int | None = None,
    refiner: str | None = None,
    objective: str = DEFAULT_OBJECTIVE,
    workers: int | None = None,
    scheduler: str | None = None,
    factors: str | Path | None = None,
    seed: int = 0,
    fresh: bool = False,
    progress: bool | Callable[[Progress], None] = False,
    on_start: Callable[[CalibrationPlan], None] | None = None,
    option_style: OptionStyle = "python",
) -> CalibrationResult:
    """Calibrate the datasheet (a TOML path or a Datasheet) to the recorded logs (CSV/Parquet
    paths) and write the outputs to ``out``; see the module docstring.

    ``backend``: mujoco by default (a design is many replays; MuJoCo is the
    faster engine for them, and both engines give the same swing frequencies).
    ``hydraulics``/``slew_mapping``/``luff_mapping``/``segments``: the replay,
    as for ``grabtwin simulate``. ``design``: lhs (``runs`` points, default 10
    per factor, ``seed``) or factorial (``levels`` per factor, at most
    MAX_FACTORIAL_RUNS runs). ``refine``: refinement budget in evaluations
    (0: none; default 10 per factor). ``refiner``: the refinement's
    Nelder-Mead, "scipy" or "optimistix" (default
    grabtwin.calibrate.refine.DEFAULT_REFINER; a resumed refinement must keep
    the refiner that made its runs). ``objective``: what the design and the
    refinement maximise: "fid" (the source design's FID), or the mean of FID
    and the swing's gain and/or decay fidelity, "fid+gain", "fid+decay",
    "fid+gain+decay" (grabtwin.calibrate.swing_fidelity; "gain" needs the
    logs' grab sensors). result.json reports all three whichever is chosen.
    ``workers``: local processes (default
    one per available core; 1 runs in this process) or ``scheduler``: a
    dask.distributed address. ``factors``: a factor file (default: the
    packaged bands). ``progress``: True shows a bar on stderr; a callable gets
    every recorded evaluation (grabtwin.calibrate.calibration.Progress).
    ``on_start`` gets the plan before the first run. ``option_style``: how
    error messages name the arguments ("python" keywords or "cli" options).

    Raises CalibrateInputError (a ValueError) for bad arguments, a stored
    run set of other inputs (pass ``fresh=True``) and what the readers refuse
    (DatasheetError, LogError, FileNotFoundError); CalibrationError when
    every evaluation failed; CalibrationInterrupted on Ctrl-C during the runs.
    """
    from grabtwin.calibrate.calibration import run_calibration
    from grabtwin.calibrate.objective import ReplayObjective, TermUnavailable
    from grabtwin.calibrate.report import write_outputs
    from grabtwin.calibrate.store import RunStore, StoreError
    from grabtwin.calibrate.factors import starting_values
    from grabtwin.io.datasheet import Datasheet, load_datasheet

    style = option_style
    if style not in ("python", "cli"):
        raise ValueError(f"option_style must be 'python' or 'cli' (got {style!r})")
    n = lambda k: _name(k, style)  # noqa: E731
    if design not in DESIGNS:
        raise CalibrateInputError(f"{n('design')} must be one of {', '.join(DESIGNS)} (got {design!r})")
    _check_count(n("runs"), runs, 1)
    _check_count(n("levels"), levels, 2)
    _check_count(n("refine"), refine, 0)
    refine_settings = _refine_settings(refiner, style)
    terms = objective_terms(objective, n("objective"))
    _check_count(n("workers"), workers, 1)
    _check_count(n("seed"), seed, 0)
    fresh_hint = f"Rerun with {n('fresh')}" if style == "cli" else "Call again with fresh=True"

    options = replay_options_for(backend, hydraulics, slew_mapping, luff_mapping, segments, style)
    ds = datasheet if isinstance(datasheet, Datasheet) else load_datasheet(datasheet)
    log_paths = [Path(logs)] if isinstance(logs, (str, Path)) else [Path(p) for p in logs]
    if not log_paths:
        raise CalibrateInputError("no recorded log given")
    seen: dict[str, Path] = {}
    for p in log_paths:
        if not p.is_file():
            raise FileNotFoundError(2, "no such log file", str(p))
        digest = _file_sha256(p)
        if digest in seen:
            raise CalibrateInputError(f"{p}: the same recording as {seen[digest]} (given twice)")
        seen[digest] = p
    replay_objective = ReplayObjective(ds, tuple(str(p) for p in log_paths), options, terms=terms)
    try:
        recorded = replay_objective.recorded()  # reads and analyses the logs here: bad logs fail now, not in every run
    except TermUnavailable as exc:
        raise CalibrateInputError(f"{exc} (choose {n('objective')} without it)") from None

    factors_path = None if factors is None else Path(factors)
    chosen, dropped = resolve_factors(ds, factors_path, hydraulics, levels, style=style, fmus=options.fmus,
                                      terms=terms)
    n_runs = _design_size(design, chosen, runs, levels, style)
    budget = refine if refine is not None else DEFAULT_REFINE_PER_FACTOR * len(chosen)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CalibrateInputError(f"{n('out')} {out}: exists and is not a directory")
    key = _store_key(ds, log_paths, chosen, design, n_runs, seed, options, replay_objective)
    executor, executor_label = _executor(workers, scheduler, style)
    out.mkdir(parents=True, exist_ok=True)
    store_path = out / "runs.sqlite"
    try:
        store = RunStore(store_path, key, start_over=fresh)
    except StoreError as exc:
        executor.close()
        raise CalibrateInputError(f"{exc} {fresh_hint} to discard the stored runs, or use another "
                                  f"{n('out')}.") from None

    n_design = 1 + (n_runs if n_runs is not None else math.prod(f.levels for f in chosen))
    resumed = store.count()
    plan = CalibrationPlan(
        factors=tuple(chosen), dropped_factors=tuple(dropped), logs=tuple(r.name for r in recorded),
        backend=options.backend, hydraulics=options.hydraulics, design=design, design_runs=n_design - 1,
        refine_budget=budget, executor=executor_label, resumed_runs=resumed, refiner=refine_settings.refiner,
        objective="+".join(terms),
    )
    if on_start is not None:
        on_start(plan)
    sim_s_per_run = sum(float(r.log.time[-1] - r.log.time[0]) for r in recorded)
    clock = _PhaseClock(n_design + budget, min(resumed, n_design + budget), progress is True,
                        progress if callable(progress) else None,
                        "FID" if terms == ("fid",) else "+".join(terms))
    t0 = time.perf_counter()
    try:
        with store, executor:
            outcome = run_calibration(
                replay_objective, chosen, starting_values(ds, chosen), store=store, design=DESIGNS[design],
                runs=n_runs, seed=seed, executor=executor, refine_evaluations=budget,
                refine_starts=REFINE_STARTS, refine_settings=refine_settings, progress=clock,
            )
            records = store.completed_runs()
    except StoreError as exc:
        raise CalibrateInputError(f"{exc} {fresh_hint} to discard the stored runs, or use another "
                                  f"{n('out')}.") from None
    except KeyboardInterrupt:
        raise CalibrationInterrupted(store_path) from None
    finally:
        clock.close()
    wall = time.perf_counter() - t0

    result = write_outputs(
        out=out, datasheet=ds, objective=replay_objective, recorded=recorded, factors=chosen,
        outcome=outcome, records=records, settings={
            "datasheet": ds.source if isinstance(datasheet, Datasheet) else str(datasheet), "logs": [str(p) for p in log_paths], "backend": options.backend,
            "hydraulics": options.hydraulics, "design": design, "design_runs": n_design - 1,
            "seed": seed, "refine_budget": budget,
            "refiner": refine_settings.refiner, "objective": "+".join(terms), "executor": executor_label,
            "factors_file": None if factors is None else str(factors),
            "dropped_factors": [f.key for f in dropped],
        },
        timing=_timing(clock, t0, wall, outcome, sim_s_per_run),
    )
    calibrated_path = out / result["outputs"]["datasheet"]
    return CalibrationResult(
        out_dir=out, datasheet_path=calibrated_path, datasheet=load_datasheet(calibrated_path),
        parameters=dict(outcome.best_parameters), initial_parameters=dict(outcome.initial_parameters),
        fid=float(result["fid"]), fid_initial=result["fid_initial"], result=result,
        factors=tuple(chosen), dropped_factors=tuple(dropped),
    )
