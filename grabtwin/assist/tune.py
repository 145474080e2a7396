"""``grabtwin tune``: virtual commissioning of the swing damping controller
(grabtwin.assist.damping) in the full twin.

For each cable length, independently: the textbook setting (TEXTBOOK_GAINS:
damping ratio 0.7 at the swing's own frequency, the slew given back at it;
what a commissioning engineer would set by hand, as the calibration starts
from the datasheet's ballpark) and a Latin hypercube (``runs`` points,
seed 0, grabtwin.calibrate.design) over the controller's three pole
settings in the box

    damping_ratio in [0.2, 1.2], frequency_ratio in [0.6, 1.3], pole_ratio in [0.2, 2.0]

(inside grabtwin.assist.damping.GAIN_BOUNDS), then a bounded Nelder-Mead
(grabtwin.calibrate.refine, ``refine`` new evaluations) from the best of
those: the tuned gains are never worse than the textbook ones. One evaluation is one standard slew-and-stop in the full twin
(grabtwin.assist.closed_loop.run_closed_loop: both FMUs, 2 bar of seeded
pressure noise, the soft sensor in the loop) with a DampingSettings of one
DampingGains at that length, judged against the uncontrolled run of the
same length (run once, stored like the others) by slew_figures. Its cost:

    residual_ratio + 2 max(0, added_periods - 1) + 0.5 max(0, |end_error_deg| - 0.5)
        + (0 if within_pressures else 1) + 0.5 max(0, max(|valve_min|, |valve_max|) - 0.95)

which encodes the acceptance targets: the residual swing 10 s after the
stop at most 10 % of the uncontrolled one (the first term is 0.1 there),
at most one swing period of added slew time, the slew's end within 0.5 deg
of where the operator's command alone takes it, the pressures clear of tank
and relief, the valve at most 0.95 (a margin to saturation). The terms
other than the residual are zero where their target is met, so among gains
that meet every target the one of least residual wins. COST_VERSION names
this definition in the run store's key.

After the tuning, per length, the baselines of the same manoeuvre (the
tuned controller, the pressure PID of grabtwin.assist.pressure_pid, ZV and
ZVD input shaping of grabtwin.assist.shaping) at the cable length and told
a length whose map frequency is 15 % off either way
(cable_length_for_frequency_error): the PID's kp is the one of least
residual of a scan of PID_KP_SCAN at the right length.

Resumable: every evaluation (the uncontrolled runs and the baselines
included) is committed to one grabtwin.calibrate.store.RunStore in
DIR/runs.sqlite as it finishes, keyed by everything the results depend on
(the datasheet's values, the backend, the lengths, the budgets, the
manoeuvre, the noise, the cost's version); calling again with the same
inputs evaluates only what is missing, and since every evaluation is
deterministic the refinement replays its stored points and goes on where
it stopped: a tune killed at any point and resumed ends with the result of
an uninterrupted one, having run no evaluation twice. The store's phases
hold: ``initial`` the references (the uncontrolled run and the baselines),
``doe`` the design, ``refine`` the Nelder-Mead's points; its ``fid``
column holds 1 - cost (the calibration's convention, cost = 1 - FID, so
that RunStore.best is the least cost), the exact cost and the figures are
in ``components``. Run indices: STRIDE per cable length (length k's runs
are k * STRIDE + j).

Outputs in DIR: datasheet.toml (a copy of the input), damping.toml (the
best gains per length, for DampingController.from_file), gains.csv,
baselines.csv, tune.json, decay.png and decay_L{length}m.png; SI units
throughout (m, deg where the name says so, s).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import queue
import shutil
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from grabtwin.assist.closed_loop import (
    ClosedLoopRun,
    SlewFigures,
    SlewManoeuvre,
    cable_length_for_frequency_error,
    default_luff_rad,
    run_closed_loop,
    slew_figures,
)
from grabtwin.assist.damping import (
    CONTROLLER_SENSING,
    CONTROLLER_VERSION,
    GAIN_BOUNDS,
    DampingGains,
    DampingSettings,
    valve_flow_gain_rad_s,
)

__all__ = [
    "BOX",
    "COST_DEFINITION",
    "COST_VERSION",
    "DEFAULT_CABLE_LENGTHS_M",
    "DEFAULT_REFINE",
    "DEFAULT_RUNS",
    "FREQUENCY_ERRORS",
    "METHODS",
    "PID_KP_SCAN",
    "TEXTBOOK_GAINS",
    "BaselineRow",
    "LengthResult",
    "TuneError",
    "TuneInputError",
    "TuneResult",
    "acceptance",
    "cable_lengths_from_text",
    "tune",
    "tune_cost",
]

COST_VERSION = 1
COST_DEFINITION = ("residual_ratio + 2*max(0, added_periods - 1) + 0.5*max(0, |end_error_deg| - 0.5) "
                   "+ (0 if within_pressures else 1) + 0.5*max(0, max(|valve_min|, |valve_max|) - 0.95)")
# The targets the cost encodes (tune.json states them; ``acceptance`` checks them).
TARGETS = {"residual_ratio_max": 0.10, "added_periods_max": 1.0, "end_error_deg_max": 0.5,
           "within_pressures": True, "valve_abs_max": 0.95}
DEFAULT_CABLE_LENGTHS_M = (5.0, 15.0, 40.0)
DEFAULT_RUNS = 8
DEFAULT_REFINE = 12
BOX = {"damping_ratio": (0.2, 1.2), "frequency_ratio": (0.6, 1.3), "pole_ratio": (0.2, 2.0)}
GAIN_NAMES = tuple(BOX)
# The design's first point at every length (run index 0 of the doe phase).
# On the sample machine at 15 m it costs 0.047 (0.6 % residual, 1.02
# periods added: BENCHMARKS.md, the damping benchmark), the refinement's
# start there; the first tune without it had found, with 8 design points,
# none clear of relief.
TEXTBOOK_GAINS = {"damping_ratio": 0.7, "frequency_ratio": 1.0, "pole_ratio": 1.0}
FREQUENCY_ERRORS = (0.0, 0.15, -0.15)
PID_KP_SCAN = (0.05, 0.05 + 0.25 / 3.0, 0.05 + 0.5 / 3.0, 0.3)  # 4 values evenly over [0.05, 0.3] valve per MPa
METHODS = ("uncontrolled", "damping", "pid", "zv", "zvd")
DESIGN_SEED = 0  # the Latin hypercube's (the same design at every length)
NOISE_PA = 2.0e5  # the pressure noise the controller reads (run_closed_loop's default)
NOISE_SEED = 0
STRIDE = 100_000  # run indices per cable length, in each phase
SERIES_STEP = 5  # every 5th sample (0.05 s) of the swing kept per run, for the plots
FAILED_COST = 1.0e3  # above every real cost: the simplex moves away from a failed point

for _name, (_lo, _hi) in BOX.items():  # the box must be one the controller's file format accepts
    assert GAIN_BOUNDS[_name][0] <= _lo < _hi <= GAIN_BOUNDS[_name][1], _name

# Baselines per length, run index k * STRIDE + 1 + position (0 is the uncontrolled run):
# the scan first (its best kp is what the PID's robustness runs use), then those.
_PLAN_A = (("damping", 0.15), ("damping", -0.15), ("zv", 0.0), ("zv", 0.15), ("zv", -0.15),
           ("zvd", 0.0), ("zvd", 0.15), ("zvd", -0.15)) + tuple(("pid", 0.0) for _ in PID_KP_SCAN)
_PLAN_B = (("pid", 0.15), ("pid", -0.15))

OptionStyle = Literal["python", "cli"]


class TuneInputError(ValueError):
    """A bad argument or input file; the message names it (``grabtwin tune``: exit 2)."""


class TuneError(RuntimeError):
    """The tune cannot produce a result (the uncontrolled run or every evaluation at a length failed)."""


# --- the cost ---------------------------------------------------------------------

def _as_mapping(figures: SlewFigures | Mapping[str, Any]) -> Mapping[str, Any]:
    return dataclasses.asdict(figures) if isinstance(figures, SlewFigures) else figures


def tune_cost(figures: SlewFigures | Mapping[str, Any]) -> float:
    """The cost of one run's figures (COST_DEFINITION)."""
    f = _as_mapping(figures)
    return (float(f["residual_ratio"])
            + 2.0 * max(0.0, float(f["added_periods"]) - 1.0)
            + 0.5 * max(0.0, abs(float(f["end_error_deg"])) - 0.5)
            + (0.0 if f["within_pressures"] else 1.0)
            + 0.5 * max(0.0, max(abs(float(f["valve_min"])), abs(float(f["valve_max"]))) - 0.95))


def acceptance(figures: SlewFigures | Mapping[str, Any]) -> dict[str, bool]:
    """Which of the targets (TARGETS) the figures meet, and whether all are."""
    f = _as_mapping(figures)
    met = {"residual": float(f["residual_ratio"]) <= TARGETS["residual_ratio_max"],
           "added_time": float(f["added_periods"]) <= TARGETS["added_periods_max"],
           "end": abs(float(f["end_error_deg"])) <= TARGETS["end_error_deg_max"],
           "pressures": bool(f["within_pressures"]),
           "valve": max(abs(float(f["valve_min"])), abs(float(f["valve_max"]))) <= TARGETS["valve_abs_max"]}
    met["all"] = all(met.values())
    return met


# --- results ----------------------------------------------------------------------

@dataclass(frozen=True)
class LengthResult:
    """The tuned gains at one cable length and what they achieve."""

    cable_length_m: float
    gains: DampingGains
    cost: float
    figures: SlewFigures  # against the uncontrolled run of this length
    acceptance: dict[str, bool]
    best_phase: str  # 'doe' | 'refine'
    best_run_index: int
    doe_best_cost: float | None
    refine_stop_reason: str | None  # 'budget' | 'converged' | ...; None without a refinement
    pid_kp: float | None  # the PID baseline's kp (least residual of PID_KP_SCAN)


@dataclass(frozen=True)
class BaselineRow:
    """One row of baselines.csv."""

    cable_length_m: float
    method: str  # METHODS
    frequency_error: float  # the controller was told a length whose map frequency is this far off
    told_cable_length_m: float  # what it was told (the cable length itself at 0)
    kp: float | None  # the PID's
    figures: SlewFigures | None  # None when the run failed
    error: str | None


@dataclass(frozen=True)
class TuneResult:
    """A finished tune; ``result`` is the content of tune.json."""

    out_dir: Path
    lengths: tuple[LengthResult, ...]
    settings: DampingSettings  # what damping.toml holds
    baselines: tuple[BaselineRow, ...]
    evaluations: int  # in the store, every phase
    # How much of the work this call did itself: differs between an
    # interrupted-and-resumed tune and an uninterrupted one, so not compared.
    evaluations_done: int = field(compare=False)
    evaluations_skipped: int = field(compare=False)
    wall_time_s: float = field(compare=False)
    result: dict[str, Any] = field(compare=False, default_factory=dict)

    @property
    def damping_file(self) -> Path:
        return self.out_dir / "damping.toml"

    def summary(self) -> str:
        """The table ``grabtwin tune`` prints."""
        lines = ["| cable [m] | damping ratio | frequency ratio | pole ratio | cost | residual | "
                 "added [periods] | end [deg] | targets |", "|---|---|---|---|---|---|---|---|---|"]
        for r in self.lengths:
            g, f = r.gains, r.figures
            missed = [k for k, ok in r.acceptance.items() if k != "all" and not ok]
            lines.append(f"| {r.cable_length_m:g} | {g.damping_ratio:.3f} | {g.frequency_ratio:.3f} | "
                         f"{g.pole_ratio:.3f} | {r.cost:.3f} | {f.residual_ratio:.1%} | {f.added_periods:.2f} | "
                         f"{f.end_error_deg:+.2f} | {'met' if not missed else 'missed: ' + ', '.join(missed)} |")
        lines.append(f"{self.evaluations_done} evaluation(s) run, {self.evaluations_skipped} found in the store; "
                     f"{self.wall_time_s:.0f} s; files in {self.out_dir}")
        return "\n".join(lines)


# --- inputs -----------------------------------------------------------------------

def _opt(keyword: str, style: OptionStyle) -> str:
    cli = {"cable_lengths": "--cable-length", "out_dir": "--out", "datasheet_path": "DATASHEET"}
    return cli.get(keyword, f"--{keyword.replace('_', '-')}") if style == "cli" else keyword


def cable_lengths_from_text(text: str, *, option: str = "--cable-length") -> tuple[float, ...]:
    """``MIN:MAX:N``: N log-spaced lengths [m] (ValueError naming ``option``)."""
    from grabtwin.assist.mode_survey import parse_axis

    axis = parse_axis(text, option=option, unit="m")
    if not axis.low > 0.0:
        raise ValueError(f"{option} {text!r}: cable lengths must be > 0 m")
    return axis.values(log=True)


def _check_count(name: str, value: Any, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TuneInputError(f"{name} must be an integer (got {value!r})")
    if value < minimum:
        raise TuneInputError(f"{name} must be >= {minimum} (got {value})")
    if maximum is not None and value > maximum:
        raise TuneInputError(f"{name} must be <= {maximum} (got {value})")
    return value


def _resolve_lengths(ds, source: str, cable_lengths, style: OptionStyle) -> tuple[float, ...]:
    lo, hi = ds.cable.length_min_m, ds.cable.length_max_m
    name = _opt("cable_lengths", style)
    if cable_lengths is None:  # the defaults, clipped to the machine's range
        return tuple(sorted({min(max(v, lo), hi) for v in DEFAULT_CABLE_LENGTHS_M}))
    if isinstance(cable_lengths, str):
        try:
            lengths = cable_lengths_from_text(cable_lengths, option=name)
        except ValueError as exc:
            raise TuneInputError(str(exc)) from None
    else:
        try:
            lengths = tuple(float(v) for v in cable_lengths)
        except (TypeError, ValueError):
            raise TuneInputError(f"{name} must be cable lengths in m (got {cable_lengths!r})") from None
        if not lengths:
            raise TuneInputError(f"{name}: no cable length given")
        if any(not math.isfinite(v) for v in lengths):
            raise TuneInputError(f"{name} {list(lengths)}: cable lengths must be finite")
        if len(set(lengths)) != len(lengths):
            raise TuneInputError(f"{name} {list(lengths)}: a cable length is given twice")
        lengths = tuple(sorted(lengths))
    outside = [v for v in lengths if not lo <= v <= hi]
    if outside:
        raise TuneInputError(
            f"{name} {', '.join(f'{v:g}' for v in outside)} m: outside the datasheet's [cable] "
            f"length_min_m..length_max_m = {lo:g}..{hi:g} m ({source})")
    return lengths


def _executor(workers: int | None, scheduler: str | None, style: OptionStyle):
    from grabtwin.calibrate.executors import open_executor

    if scheduler is not None and workers is not None:
        raise TuneInputError(f"give {_opt('workers', style)} or {_opt('scheduler', style)}, not both "
                             "(dask workers are the scheduler's)")
    n = 1 if workers is None else _check_count(_opt("workers", style), workers, 1)
    return open_executor(n, scheduler, option=lambda name: _opt(name, style), bad_input=TuneInputError)


def _values_sha256(ds) -> str:
    from grabtwin.calibrate.store import canonical_json
    from grabtwin.io.datasheet import flat_values

    return hashlib.sha256(canonical_json(flat_values(ds)).encode("utf-8")).hexdigest()


def _store_key(ds, backend: str, lengths, runs: int, refine: int, manoeuvre: SlewManoeuvre, refine_settings):
    return {
        "tool": "grabtwin tune",
        "cost_version": COST_VERSION,
        "datasheet_values_sha256": _values_sha256(ds),
        "backend": backend,
        "cable_lengths_m": list(lengths),
        "runs": runs,
        "refine": refine,
        "manoeuvre": dataclasses.asdict(manoeuvre),
        "noise_pa": NOISE_PA,
        "noise_seed": NOISE_SEED,
        "design_seed": DESIGN_SEED,
        "textbook_gains": dict(TEXTBOOK_GAINS),
        "box": {k: list(v) for k, v in BOX.items()},
        "refine_settings": dataclasses.asdict(refine_settings),
        "frequency_errors": list(FREQUENCY_ERRORS),
        "pid_kp_scan": list(PID_KP_SCAN),
        "series_step": SERIES_STEP,
        # The soft sensor the controller reads the swing through: its
        # settings change every closed loop.
        "sensing": dataclasses.asdict(CONTROLLER_SENSING),
        "controller_version": CONTROLLER_VERSION,
    }


# --- one evaluation (runs in the executor's workers) --------------------------------

@dataclass(frozen=True)
class _Task:
    phase: str
    run_index: int
    parameters: dict[str, float]  # what the store identifies the run by
    method: str  # METHODS
    cable_length_m: float
    told_m: float | None = None  # the length the controller is told (None: the right one)
    gains: tuple[float, float, float] | None = None  # the damping controller's
    kp: float | None = None  # the PID's
    reference: ClosedLoopRun | None = None  # the uncontrolled run of this length
    error: str | None = None  # a run that cannot be made (a told length beyond the range)


def _figures_dict(f: SlewFigures) -> dict[str, Any]:
    return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v)) for k, v in dataclasses.asdict(f).items()}


def _run_data(run: ClosedLoopRun) -> dict[str, Any]:
    return {"cable_length_m": run.cable_length_m, "luff_rad": run.luff_rad, "stop_s": run.stop_s,
            "period_s": run.period_s, "columns": {k: np.asarray(v, dtype=float).tolist()
                                                  for k, v in run.columns.items()}}


def _run_from_data(data: Mapping[str, Any]) -> ClosedLoopRun:
    return ClosedLoopRun(float(data["cable_length_m"]), float(data["luff_rad"]), float(data["stop_s"]),
                         float(data["period_s"]), {k: np.asarray(v, dtype=float) for k, v in data["columns"].items()},
                         fed={})


class _Evaluate:
    """Picklable: one closed-loop run of a _Task; returns a dict, never raises for a failed run.

    The swing frequency map each controller would build at its first sample
    (the locked-joint map of the model at the told length: the soft
    sensor's, the shaper's and the PID's alike) is built once per told
    length and worker and handed to the controllers, which use it exactly
    as the one they would have built."""

    def __init__(self, datasheet, backend: str, manoeuvre: SlewManoeuvre):
        self.datasheet, self.backend, self.manoeuvre = datasheet, backend, manoeuvre
        self._maps: dict[float, Any] = {}

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_maps"] = {}
        return state

    def _map(self, cable_length_m: float):
        from grabtwin.model.parameters import mechanical_model
        from grabtwin.twin.swing_modes import SwingFrequencyMap

        found = self._maps.get(cable_length_m)
        if found is None:
            ds = self.datasheet
            found = SwingFrequencyMap.build(mechanical_model(ds, cable_length_m), None,
                                            cable_range_m=(ds.cable.length_min_m, ds.cable.length_max_m))
            self._maps[cable_length_m] = found
        return found

    def _controller(self, task: _Task):
        from grabtwin.assist.damping import DampingController
        from grabtwin.assist.pressure_pid import PressurePid
        from grabtwin.assist.shaping import InputShaper

        ds = self.datasheet
        if task.method == "uncontrolled":
            return None
        fmap = self._map(task.cable_length_m if task.told_m is None else task.told_m)
        if task.method == "damping":
            settings = DampingSettings((DampingGains(task.cable_length_m, *task.gains),))
            return DampingController(ds, settings, frequency_map=fmap)
        if task.method == "pid":
            return PressurePid(ds, kp=task.kp, frequency_map=fmap)
        return InputShaper(ds, task.method, frequency_map=fmap)

    def __call__(self, task: _Task) -> dict[str, Any]:
        t0 = time.perf_counter()
        if task.error is not None:
            return {"status": "failed", "error": task.error, "wall_time_s": 0.0}
        try:
            run = run_closed_loop(self.datasheet, task.cable_length_m, self._controller(task), self.manoeuvre,
                                  noise_pa=NOISE_PA, seed=NOISE_SEED, backend=self.backend,
                                  fed_cable_length_m=task.told_m)
            reference = run if task.method == "uncontrolled" else task.reference
            figures = slew_figures(self.datasheet, run, reference)
            t, x = run.columns["time"], run.columns["swing_tangential"]
            out = {"status": "ok", "figures": _figures_dict(figures),
                   "series": {"time": t[::SERIES_STEP].tolist(), "swing_tangential": x[::SERIES_STEP].tolist()}}
            if task.method == "uncontrolled":
                out["run"] = _run_data(run)
        except Exception:
            return {"status": "failed", "error": traceback.format_exc(), "wall_time_s": time.perf_counter() - t0}
        out["wall_time_s"] = time.perf_counter() - t0
        return out


# --- orchestration ----------------------------------------------------------------

def _cost(rec) -> float:
    return float(rec.components["cost"]) if rec.status == "ok" else FAILED_COST


class _Session:
    """Runs tasks: what the store holds is taken from it (checked to be the
    same run), the rest goes to the executor and is recorded as it finishes."""

    def __init__(self, store, executor, evaluate: _Evaluate, progress: Callable[[str], None] | None):
        self.store, self.executor, self.evaluate, self.progress = store, executor, evaluate, progress
        self.done = 0
        self.skipped = 0

    def run(self, tasks: Sequence[_Task]) -> dict[tuple[str, int], Any]:
        from grabtwin.calibrate.store import StoreError, param_hash

        out: dict[tuple[str, int], Any] = {}
        todo = []
        for task in tasks:
            rec = self.store.get(task.phase, task.run_index)
            if rec is None:
                todo.append(task)
                continue
            if rec.param_hash != param_hash(task.parameters):
                raise StoreError(f"{self.store.path}: stored run {task.phase}/{task.run_index} is not the run "
                                 f"this tune asks for ({rec.parameters} vs {task.parameters}); refusing to mix "
                                 "runs")
            out[(task.phase, task.run_index)] = rec
            self.skipped += 1
        for task, result in self.executor.map_unordered(self.evaluate, todo):
            rec = self._record(task, result)
            out[(task.phase, task.run_index)] = rec
            self.done += 1
            if self.progress is not None:
                cost = f"cost {rec.components['cost']:.4g}" if rec.status == "ok" else "FAILED"
                if task.phase != "initial":
                    label = f"{task.phase} {task.run_index % STRIDE}"
                elif task.method == "uncontrolled":
                    label = "uncontrolled"
                else:
                    label = f"baseline {task.method} {task.parameters['frequency_error']:+.0%}" + \
                        ("" if task.kp is None else f" kp {task.kp:.3g}")
                self.progress(f"[{self.done}] L {task.cable_length_m:g} m, {label}: {cost}")
        return out

    def _record(self, task: _Task, result: Any):
        store = self.store
        if isinstance(result, BaseException):  # the executor itself failed on this item
            return store.record(task.phase, task.run_index, task.parameters, status="failed",
                                error=f"{type(result).__name__}: {result}")
        if result.get("status") == "ok":
            cost = tune_cost(result["figures"])
            if math.isfinite(cost):
                components = {"method": task.method, "cost": cost, "figures": result["figures"],
                              "series": result["series"], "told_cable_length_m": task.told_m, "kp": task.kp}
                if "run" in result:
                    components["run"] = result["run"]
                return store.record(task.phase, task.run_index, task.parameters, status="ok", fid=1.0 - cost,
                                    components=components, wall_time_s=result["wall_time_s"])
            result = {"error": f"non-finite cost {cost!r} from figures {result['figures']}",
                      "wall_time_s": result["wall_time_s"]}
        return store.record(task.phase, task.run_index, task.parameters, status="failed",
                            error=result.get("error") or "failed", wall_time_s=result.get("wall_time_s"))


def _gain_parameters(length: float, values: Mapping[str, float]) -> dict[str, float]:
    return {"cable_length": float(length), **{k: float(values[k]) for k in GAIN_NAMES}}


def _factors():
    from grabtwin.calibrate.factors import Factor

    return tuple(Factor(f"damping.{k}", lo, hi) for k, (lo, hi) in BOX.items())


class _RefineBook:
    """One length's refinement: the j-th distinct new point gets run index
    k * STRIDE + j, so a resumed refinement (same costs, same points) numbers
    its runs like an uninterrupted one."""

    def __init__(self, k: int, length: float, doe_records: Sequence[Any]):
        self.k, self.length = k, length
        self.records = {r.param_hash: r for r in doe_records}
        self.counter = 0

    def tasks(self, points: Sequence[np.ndarray], factors) -> tuple[list[str], list[_Task]]:
        from grabtwin.calibrate.factors import factor_values
        from grabtwin.calibrate.store import param_hash

        hashes, new = [], []
        for u in points:
            values = factor_values(factors, u)
            params = _gain_parameters(self.length, {k: values[f"damping.{k}"] for k in GAIN_NAMES})
            h = param_hash(params)
            hashes.append(h)
            if h in self.records or any(t.parameters == params for t in new):
                continue
            new.append(_Task("refine", self.k * STRIDE + self.counter, params, "damping", self.length,
                             gains=tuple(params[n] for n in GAIN_NAMES)))
            self.counter += 1
        return hashes, new


class _Stop(Exception):
    pass


def _refine_lockstep(session: _Session, books: dict[int, _RefineBook], starts: dict[int, tuple[list[float], float]],
                     budget: int, settings, references: dict[int, ClosedLoopRun]) -> dict[int, Any]:
    """One Nelder-Mead per length (grabtwin.calibrate.refine.refine, one
    start each) in its own thread; each round's points of every length still
    refining go to the executor together, so that the lengths' refinements
    run side by side on the workers. Each length's trajectory depends only
    on its own costs: the rounds' make-up does not change the result."""
    from grabtwin.calibrate.refine import refine

    factors = _factors()
    outboxes = {k: queue.Queue() for k in starts}
    outcomes: dict[int, Any] = {}

    def worker(k: int) -> None:
        def batch_cost(points):
            reply: queue.Queue = queue.Queue(maxsize=1)
            outboxes[k].put(("eval", list(points), reply))
            answer = reply.get()
            if answer is None:
                raise _Stop
            return answer

        try:
            result = refine(batch_cost, [starts[k]], [budget], settings)
            outboxes[k].put(("done", result[0] if result else None, None))
        except BaseException as exc:  # handed to the coordinating thread
            outboxes[k].put(("error", exc, None))

    threads = [threading.Thread(target=worker, args=(k,), daemon=True) for k in sorted(starts)]
    for t in threads:
        t.start()
    unanswered: list[queue.Queue] = []
    try:
        active = sorted(starts)
        while active:
            requests, still = [], []
            for k in active:  # length order: every round deterministic
                kind, payload, reply = outboxes[k].get()
                if kind == "eval":
                    requests.append((k, payload, reply))
                    unanswered.append(reply)
                    still.append(k)
                elif kind == "done":
                    outcomes[k] = payload
                else:
                    raise payload
            active = still
            if not requests:
                continue
            planned = []
            tasks: list[_Task] = []
            for k, points, reply in requests:
                hashes, new = books[k].tasks(points, factors)
                tasks += [dataclasses.replace(t, reference=references[k]) for t in new]
                planned.append((k, hashes, reply))
            for rec in session.run(tasks).values():
                books[int(rec.run_index) // STRIDE].records[rec.param_hash] = rec
            for k, hashes, reply in planned:
                reply.put([_cost(books[k].records[h]) for h in hashes])
                unanswered.remove(reply)
    finally:
        for reply in unanswered:
            reply.put(None)
        for t in threads:
            t.join(timeout=5.0)
    return outcomes


# --- the function -----------------------------------------------------------------

def tune(datasheet_path: str | Path, out_dir: str | Path, *, cable_lengths: str | Sequence[float] | None = None,
         backend: str = "pybullet", workers: int | None = None, scheduler: str | None = None,
         runs: int = DEFAULT_RUNS, refine: int = DEFAULT_REFINE, fresh: bool = False,
         manoeuvre: SlewManoeuvre = SlewManoeuvre(), progress: bool | Callable[[str], None] = False,
         option_style: OptionStyle = "python") -> TuneResult:
    """Tune the damping controller for the machine of ``datasheet_path`` in
    the full twin and write the outputs to ``out_dir`` (see the module
    docstring).

    ``cable_lengths``: lengths [m], or "MIN:MAX:N" (N log-spaced); default
    DEFAULT_CABLE_LENGTHS_M clipped to the datasheet's [cable] range.
    ``backend``: the physics engine. ``workers``: local processes (default
    1, in this process) or ``scheduler``: a dask.distributed address.
    ``runs``: Latin hypercube points per length; ``refine``: Nelder-Mead
    evaluations per length (0: none). ``fresh``: discard the stored runs.
    ``manoeuvre``: the slew-and-stop every run makes (default the standard
    90 deg; the acceptance targets are stated for it). ``progress``: True
    prints a line per evaluation on stderr; a callable gets those lines.
    ``option_style``: whether error messages name the Python keywords or
    the command's options.

    Raises TuneInputError (a ValueError) for bad arguments, a store of other
    inputs (pass ``fresh=True``) and what the datasheet reader refuses;
    TuneError when a length's uncontrolled run or all its evaluations fail.
    """
    from grabtwin.calibrate.design import design_points
    from grabtwin.calibrate.refine import RefineSettings
    from grabtwin.calibrate.store import RunStore, StoreError
    from grabtwin.io.datasheet import load_datasheet
    from grabtwin.twin.machine import BACKENDS

    t0 = time.perf_counter()
    style = option_style
    if style not in ("python", "cli"):
        raise ValueError(f"option_style must be 'python' or 'cli' (got {style!r})")
    n = lambda k: _opt(k, style)  # noqa: E731
    if backend not in BACKENDS:
        raise TuneInputError(f"{n('backend')} must be one of {', '.join(BACKENDS)} (got {backend!r})")
    runs = _check_count(n("runs"), runs, 1, STRIDE - 1)  # a length's runs are numbered within its STRIDE
    refine = _check_count(n("refine"), refine, 0, STRIDE - 1)
    if not isinstance(manoeuvre, SlewManoeuvre):
        raise TuneInputError(f"{n('manoeuvre')} must be a SlewManoeuvre (got {manoeuvre!r})")
    datasheet_path = Path(datasheet_path)
    ds = load_datasheet(datasheet_path)  # DatasheetError (a ValueError) names the file, the field, the problem
    try:
        # The ramp is the machine's unless given (SlewManoeuvre.for_machine);
        # resolved here, so that the store's key holds the one the runs make.
        manoeuvre = manoeuvre.for_machine(ds, default_luff_rad(ds))
        manoeuvre.stop_s(valve_flow_gain_rad_s(ds, 0.0, 0.0, 1.0))
        if not manoeuvre.after_stop_periods >= 1.0:
            raise ValueError(f"after_stop_periods {manoeuvre.after_stop_periods:g}: the residual is judged over "
                             "one swing period, which must lie inside the run")
    except ValueError as exc:
        raise TuneInputError(f"{n('manoeuvre')}: {exc}") from None
    source = str(datasheet_path)
    lengths = _resolve_lengths(ds, source, cable_lengths, style)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise TuneInputError(f"{n('out_dir')} {out}: exists and is not a directory")
    refine_settings = RefineSettings()
    key = _store_key(ds, backend, lengths, runs, refine, manoeuvre, refine_settings)
    executor, executor_label = _executor(workers, scheduler, style)
    fresh_hint = f"rerun with {n('fresh')}" if style == "cli" else "call again with fresh=True"
    out.mkdir(parents=True, exist_ok=True)
    try:
        store = RunStore(out / "runs.sqlite", key, start_over=fresh)
    except StoreError as exc:
        executor.close()
        raise TuneInputError(f"{exc} ({fresh_hint} to discard the stored runs, or use another "
                             f"{n('out_dir')})") from None
    copy = out / "datasheet.toml"
    if not (copy.exists() and copy.resolve() == datasheet_path.resolve()):
        shutil.copyfile(datasheet_path, copy)

    say = progress if callable(progress) else ((lambda line: print(f"tune: {line}", file=sys.stderr, flush=True))
                                               if progress else None)
    evaluate = _Evaluate(ds, backend, manoeuvre)
    try:
        with store, executor:
            session = _Session(store, executor, evaluate, say)
            if say is not None:
                say(f"{len(lengths)} cable length(s) {', '.join(f'{v:g}' for v in lengths)} m: "
                    f"1 textbook + {runs} design + {refine} refinement runs each, {backend}, {executor_label}"
                    + (f"; {store.count()} run(s) in the store" if store.count() else ""))
            body = _tune_body(session, ds, lengths, runs, refine, refine_settings, design_points)
            records = store.completed_runs()
            total, failed = store.count(), store.count(status="failed")
    except StoreError as exc:
        raise TuneInputError(f"{exc} ({fresh_hint} to discard the stored runs)") from None
    wall = time.perf_counter() - t0
    return _write_outputs(out, ds, source, lengths, body, records, total, failed, session, wall, {
        "datasheet": source, "backend": backend, "cable_lengths_m": list(lengths), "runs": runs, "refine": refine,
        "executor": executor_label, "fresh": bool(fresh), "manoeuvre": dataclasses.asdict(manoeuvre),
        "noise_pa": NOISE_PA, "noise_seed": NOISE_SEED, "design": "textbook + lhs",
        "textbook_gains": dict(TEXTBOOK_GAINS), "design_seed": DESIGN_SEED,
        "box": {k: list(v) for k, v in BOX.items()}, "refiner": refine_settings.refiner,
        "refine_settings": dataclasses.asdict(refine_settings),
    })


@dataclass
class _Body:
    best: dict[int, Any]  # length index -> its best RunRecord
    doe_best: dict[int, Any]
    refine_outcomes: dict[int, Any]
    uncontrolled: dict[int, Any]
    baselines: dict[int, list[tuple[str, float, float, float | None, Any]]]  # (method, e, told, kp, record)
    pid_kp: dict[int, float | None]
    pid_scan: dict[int, list[tuple[float, float | None]]]


def _last_line(text: str | None) -> str:
    lines = (text or "").strip().splitlines()
    return lines[-1] if lines else "failed"


def _tune_body(session: _Session, ds, lengths, runs, refine_budget, refine_settings, design_points) -> _Body:
    factors = _factors()
    # The uncontrolled runs: every other run of a length is judged against its own.
    tasks = [_Task("initial", k * STRIDE, {"cable_length": L, "method": 0.0}, "uncontrolled", L)
             for k, L in enumerate(lengths)]
    unc = session.run(tasks)
    references: dict[int, ClosedLoopRun] = {}
    for k, L in enumerate(lengths):
        rec = unc[("initial", k * STRIDE)]
        if rec.status != "ok":
            raise TuneError(f"L {L:g} m: the uncontrolled run failed: {_last_line(rec.error)}")
        references[k] = _run_from_data(rec.components["run"])

    # The design, every length's points in one batch.
    points = [{f"damping.{g}": v for g, v in TEXTBOOK_GAINS.items()},
              *design_points("lhs", factors, runs, DESIGN_SEED)]
    tasks = []
    for k, L in enumerate(lengths):
        for j, p in enumerate(points):
            params = _gain_parameters(L, {g: p[f"damping.{g}"] for g in GAIN_NAMES})
            tasks.append(_Task("doe", k * STRIDE + j, params, "damping", L,
                               gains=tuple(params[g] for g in GAIN_NAMES), reference=references[k]))
    doe = session.run(tasks)
    doe_by_length = {k: [doe[("doe", k * STRIDE + j)] for j in range(len(points))] for k in range(len(lengths))}

    # The refinement from each length's best design point.
    order = lambda r: (_cost(r), {"doe": 0, "refine": 1}[r.phase], r.run_index)  # noqa: E731
    doe_best = {}
    for k, recs in doe_by_length.items():
        ok = [r for r in recs if r.status == "ok"]
        doe_best[k] = min(ok, key=order) if ok else None
    starts = {k: ([f.to_unit(r.parameters[f.key.split(".", 1)[1]]) for f in factors], _cost(r))
              for k, r in doe_best.items() if r is not None}
    books = {k: _RefineBook(k, lengths[k], doe_by_length[k]) for k in range(len(lengths))}
    outcomes = _refine_lockstep(session, books, starts, refine_budget, refine_settings, references) \
        if refine_budget > 0 and starts else {}
    best = {}
    for k, L in enumerate(lengths):
        ok = [r for r in books[k].records.values() if r.status == "ok"]
        if not ok:
            first = doe_by_length[k][0]
            raise TuneError(f"L {L:g} m: all {len(books[k].records)} evaluations failed; first error: "
                            f"{_last_line(first.error)}")
        best[k] = min(ok, key=order)

    # The baselines: the PID's scan and the robustness runs first, then the PID's own.
    told: dict[tuple[int, float], tuple[float | None, str | None]] = {}
    for k, L in enumerate(lengths):
        for e in FREQUENCY_ERRORS:
            if e == 0.0:
                told[(k, e)] = (None, None)
                continue
            try:
                told[(k, e)] = (cable_length_for_frequency_error(ds, L, e), None)
            except ValueError as exc:
                told[(k, e)] = (None, f"the told cable length: {exc}")

    def baseline(k: int, j: int, method: str, e: float, kp: float | None) -> _Task:
        L = lengths[k]
        t, error = told[(k, e)]
        params = {"cable_length": L, "method": float(METHODS.index(method)), "frequency_error": e}
        gains = None
        if method == "damping":
            gains = tuple(best[k].parameters[g] for g in GAIN_NAMES)
            params.update({g: best[k].parameters[g] for g in GAIN_NAMES})
        if kp is not None:
            params["kp"] = kp
        return _Task("initial", k * STRIDE + 1 + j, params, method, L, told_m=t, gains=gains, kp=kp,
                     reference=references[k], error=error)

    plan_a = []
    for k in range(len(lengths)):
        scan = iter(PID_KP_SCAN)
        for j, (method, e) in enumerate(_PLAN_A):
            plan_a.append((k, j, method, e, next(scan) if method == "pid" else None))
    done_a = session.run([baseline(*p) for p in plan_a])
    pid_kp: dict[int, float | None] = {}
    pid_scan: dict[int, list[tuple[float, float | None]]] = {}
    for k in range(len(lengths)):
        scan = [(kp, done_a[("initial", k * STRIDE + 1 + j)]) for (kk, j, m, e, kp) in plan_a if kk == k and m == "pid"]
        pid_scan[k] = [(kp, r.components["figures"]["residual_ratio"] if r.status == "ok" else None) for kp, r in scan]
        ok = [(r.components["figures"]["residual_ratio"], i, kp) for i, (kp, r) in enumerate(scan) if r.status == "ok"]
        pid_kp[k] = min(ok)[2] if ok else None
    plan_b = [(k, len(_PLAN_A) + j, method, e, pid_kp[k]) for k in range(len(lengths))
              for j, (method, e) in enumerate(_PLAN_B) if pid_kp[k] is not None]
    done_b = session.run([baseline(*p) for p in plan_b])

    baselines: dict[int, list] = {}
    for k, L in enumerate(lengths):
        rows = []
        for e in FREQUENCY_ERRORS:
            rows.append(("uncontrolled", e, L, None, unc[("initial", k * STRIDE)]))
        rows.append(("damping", 0.0, L, None, best[k]))  # the tuned evaluation itself
        for (kk, j, method, e, kp) in plan_a + plan_b:
            if kk != k or (method == "pid" and e == 0.0 and kp != pid_kp[k]):
                continue
            rec = (done_a if j < len(_PLAN_A) else done_b)[("initial", k * STRIDE + 1 + j)]
            t = told[(k, e)][0]
            rows.append((method, e, L if t is None else t, kp, rec))
        if pid_kp[k] is None:  # every scan run failed: the PID rows say so
            for (kk, j, method, e, kp) in plan_a:
                if kk == k and method == "pid" and kp == PID_KP_SCAN[0]:
                    rows.append(("pid", 0.0, L, kp, done_a[("initial", k * STRIDE + 1 + j)]))
        rank = {m: i for i, m in enumerate(METHODS)}
        rows.sort(key=lambda r: (rank[r[0]], FREQUENCY_ERRORS.index(r[1])))
        baselines[k] = rows
    return _Body(best, doe_best, outcomes, unc, baselines, pid_kp, pid_scan)


# --- outputs ----------------------------------------------------------------------

def _g(x: Any) -> str:
    return "" if x is None else repr(float(x))


def _write_outputs(out: Path, ds, source: str, lengths, body: _Body, records, total: int, failed: int,
                   session: _Session, wall: float, inputs: dict[str, Any]) -> TuneResult:
    from grabtwin.assist.damping import write_damping_file

    results: list[LengthResult] = []
    for k, L in enumerate(lengths):
        rec = body.best[k]
        figures = SlewFigures(**rec.components["figures"])
        outcome = body.refine_outcomes.get(k)
        results.append(LengthResult(
            cable_length_m=L, gains=DampingGains(L, *(rec.parameters[g] for g in GAIN_NAMES)),
            cost=float(rec.components["cost"]), figures=figures, acceptance=acceptance(figures),
            best_phase=rec.phase, best_run_index=rec.run_index,
            doe_best_cost=None if body.doe_best[k] is None else _cost(body.doe_best[k]),
            refine_stop_reason=None if outcome is None else outcome.stop_reason, pid_kp=body.pid_kp[k]))
    settings = DampingSettings(tuple(r.gains for r in results))
    write_damping_file(out / "damping.toml", out / "datasheet.toml", settings)

    with (out / "gains.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["cable_length", "damping_ratio", "frequency_ratio", "pole_ratio", "cost", "residual_ratio",
                    "end_error_deg", "added_periods", "within_pressures"])
        for r in results:
            w.writerow([_g(r.cable_length_m), _g(r.gains.damping_ratio), _g(r.gains.frequency_ratio),
                        _g(r.gains.pole_ratio), _g(r.cost), _g(r.figures.residual_ratio),
                        _g(r.figures.end_error_deg), _g(r.figures.added_periods), int(r.figures.within_pressures)])

    columns = ["cable_length", "method", "frequency_error", "residual_ratio", "residual_amplitude_m", "end_error_deg",
               "overshoot_deg", "added_time_s", "added_periods", "within_pressures", "valve_min", "valve_max"]
    baseline_rows: list[BaselineRow] = []
    with (out / "baselines.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for k, L in enumerate(lengths):
            for method, e, told, kp, rec in body.baselines[k]:
                figures = SlewFigures(**rec.components["figures"]) if rec.status == "ok" else None
                baseline_rows.append(BaselineRow(L, method, e, told, kp, figures,
                                                 None if rec.status == "ok" else _last_line(rec.error)))
                if figures is None:  # a failed run (tune.json's baseline_failures says why): no figures
                    nan = ["nan"] * (len(columns) - 3)
                    nan[columns.index("within_pressures") - 3] = "0"  # not shown to be clear
                    w.writerow([_g(L), method, _g(e)] + nan)
                    continue
                w.writerow([_g(L), method, _g(e), _g(figures.residual_ratio), _g(figures.residual_amplitude_m),
                            _g(figures.end_error_deg), _g(figures.overshoot_deg), _g(figures.added_time_s),
                            _g(figures.added_periods), int(figures.within_pressures), _g(figures.valve_min),
                            _g(figures.valve_max)])

    plots = _plot_decay(out, lengths, body)
    by_phase = {}
    for rec in records:
        by_phase[rec.phase] = by_phase.get(rec.phase, 0) + 1
    result = {
        "tool": "grabtwin tune",
        "inputs": inputs,
        "cost": {"version": COST_VERSION, "definition": COST_DEFINITION, "targets": TARGETS,
                 "failed_run_cost": FAILED_COST,
                 "note": "figures from grabtwin.assist.closed_loop.slew_figures against the uncontrolled run "
                         "of the same length; the terms other than residual_ratio vanish where their target "
                         "is met"},
        "pid": {"kp_scan": list(PID_KP_SCAN), "unit": "valve per MPa of band-passed dp_slew",
                "choice": "least residual_ratio of the scan at the right cable length (ki = kd = 0)"},
        "lengths": [],
        "baselines_note": "the uncontrolled run does not depend on a told cable length: its row is repeated "
                          "at each frequency_error; damping at 0 is the tuned evaluation itself",
        "baseline_failures": [{"cable_length_m": b.cable_length_m, "method": b.method,
                               "frequency_error": b.frequency_error, "error": b.error}
                              for b in baseline_rows if b.error is not None],
        "evaluations": {"total": total, "done": session.done, "skipped": session.skipped, "failed": failed,
                        "by_phase": by_phase},
        "wall_time_s": wall,
        "outputs": ["datasheet.toml", "damping.toml", "gains.csv", "baselines.csv", "tune.json",
                    *[p.name for p in plots], "runs.sqlite"],
    }
    for k, r in enumerate(results):
        outcome = body.refine_outcomes.get(k)
        result["lengths"].append({
            "cable_length_m": r.cable_length_m,
            "gains": {g: getattr(r.gains, g) for g in GAIN_NAMES},
            "cost": r.cost, "figures": dataclasses.asdict(r.figures), "acceptance": r.acceptance,
            "best": {"phase": r.best_phase, "run_index": r.best_run_index},
            "doe_best_cost": r.doe_best_cost,
            "refine": None if outcome is None else {
                "start_cost": outcome.cost0, "best_cost": outcome.best_cost, "evaluations": outcome.evaluations,
                "stop_reason": outcome.stop_reason},
            "uncontrolled": body.uncontrolled[("initial", k * STRIDE)].components["figures"],
            "pid_kp": r.pid_kp,
            "pid_scan": [{"kp": kp, "residual_ratio": rr} for kp, rr in body.pid_scan[k]],
        })
    (out / "tune.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return TuneResult(out_dir=out, lengths=tuple(results), settings=settings, baselines=tuple(baseline_rows),
                      evaluations=total, evaluations_done=session.done, evaluations_skipped=session.skipped,
                      wall_time_s=wall, result=result)


def _plot_decay(out: Path, lengths, body: _Body) -> list[Path]:
    """decay.png (a panel per length) and decay_L{length}m.png: the true
    tangential swing, uncontrolled vs the tuned controller vs ZVD."""
    import matplotlib

    matplotlib.use("Agg")  # files only; never needs a display
    import matplotlib.pyplot as plt

    def series(k: int):
        unc = body.uncontrolled[("initial", k * STRIDE)].components["run"]
        lines = [("uncontrolled", np.asarray(unc["columns"]["time"]), np.asarray(unc["columns"]["swing_tangential"]),
                  "0.55")]
        damped = body.best[k].components["series"]
        lines.append(("damping (tuned)", np.asarray(damped["time"]), np.asarray(damped["swing_tangential"]), "C0"))
        for method, e, _, _, rec in body.baselines[k]:
            if method == "zvd" and e == 0.0 and rec.status == "ok":
                s = rec.components["series"]
                lines.append(("ZVD shaping", np.asarray(s["time"]), np.asarray(s["swing_tangential"]), "C1"))
        return unc, lines

    def panel(ax, k: int) -> None:
        unc, lines = series(k)
        for label, t, x, colour in lines:
            ax.plot(t, x, color=colour, lw=1.0, label=label)
        stop = float(unc["stop_s"])
        ax.axvline(stop, color="k", ls="--", lw=0.8)
        ax.annotate("stop", (stop, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                    textcoords="offset points", fontsize=8)
        start = stop + 10.0
        ax.axvspan(start, start + float(unc["period_s"]), color="0.9", zorder=0, label="residual judged")
        rec = body.best[k]
        ax.set_title(f"L = {lengths[k]:g} m: residual {rec.components['figures']['residual_ratio']:.1%} of the "
                     f"uncontrolled (cost {rec.components['cost']:.3f})", fontsize=9)
        ax.set_ylabel("tangential swing [m]")
        ax.grid(alpha=0.3)

    paths = []
    fig, axes = plt.subplots(len(lengths), 1, figsize=(9, 2.8 * len(lengths)), squeeze=False)
    for k in range(len(lengths)):
        panel(axes[k, 0], k)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "decay.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    for k, L in enumerate(lengths):
        fig, ax = plt.subplots(figsize=(9, 3.2))
        panel(ax, k)
        ax.legend(fontsize=8, loc="upper right")
        ax.set_xlabel("time [s]")
        fig.tight_layout()
        paths.append(out / f"decay_L{L:g}m.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths
