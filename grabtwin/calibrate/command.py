"""``grabtwin calibrate``: calibrate the twin's datasheet against recorded logs.

    grabtwin calibrate DATASHEET LOG [LOG ...] --out DIR [--backend pybullet|mujoco]
        [--hydraulics none|slew|full] [--design lhs|factorial] [--runs N] [--levels L]
        [--workers N] [--scheduler ADDRESS] [--factors FILE.toml] [--refine N]
        [--seed S] [--fresh]

A design of experiments over the factors (default: the packaged bands of
grabtwin/calibrate/default_factors.toml), then a bounded Nelder-Mead
refinement from the best design points, all evaluations recorded in
DIR/runs.sqlite as they finish. Rerunning the same command resumes from the
store; a command whose inputs differ (datasheet, logs, factors, design,
replay settings) is refused unless --fresh discards the store.

Outputs in DIR: calibrated.toml (datasheet format), result.json,
spectra_<log>.png (recorded vs simulated spectra, initial and calibrated),
fid_design.png (FID by run and against each factor), runs.sqlite.

Default sizes (why): the Latin hypercube has 10 points per factor (the
common n = 10 d rule for space-filling designs, Loeppky, Sacks & Welch,
Technometrics 2009) and the refinement 10 evaluations per factor, split over
two starts (one per worker of a two-core machine). For the main job, one
80 s sample log with the six factors a mechanics-only replay reads, that is
1 + 60 + 60 replays: 36 s on two cores shared with other work (MuJoCo, load
average ~2; 87 s with PyBullet), so it stays well under three minutes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_REFINE_PER_FACTOR",
    "DEFAULT_RUNS_PER_FACTOR",
    "MAX_FACTORIAL_RUNS",
    "OBJECTIVE_VERSION",
    "cmd_calibrate",
    "register",
    "resolve_factors",
]

DEFAULT_RUNS_PER_FACTOR = 10
DEFAULT_REFINE_PER_FACTOR = 10
REFINE_STARTS = 2
# A two-level full factorial of the ten default factors; three levels would be
# 59 049 replays (days). Above this the command refuses and says what to do.
MAX_FACTORIAL_RUNS = 1024
# Part of the run store key: bump when the objective's meaning changes (signals,
# weighting, combination over logs) so that an old store is not resumed.
OBJECTIVE_VERSION = 1

DESIGNS = {"lhs": "lhs", "factorial": "full"}


class CalibrateInputError(ValueError):
    """A bad command line or input file (exit status 2, one line)."""


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def register(subparsers) -> None:
    """Add this subsystem's commands to the ``grabtwin`` parser."""
    from grabtwin.cli import add_replay_arguments

    p = subparsers.add_parser(
        "calibrate",
        help="calibrate the datasheet against recorded logs (DOE + refinement)",
        description="Calibrate the twin: a design of experiments over uncertain datasheet values, then a "
                    "bounded Nelder-Mead refinement, maximising the frequency fidelity FID of the replayed "
                    "logs. Resumable: rerun the same command after an interruption.",
    )
    p.add_argument("datasheet", help="machine datasheet with the ballpark values (TOML)")
    p.add_argument("logs", nargs="+", metavar="LOG", help="recorded machine log(s) of this machine (CSV or Parquet)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory (calibrated.toml, result.json, plots, runs.sqlite)")
    # MuJoCo by default here (simulate's default is PyBullet): a design is
    # thousands of replays, MuJoCo ran the main job's design twice as fast on
    # two shared cores (benchmarks/calibration.py), and the two engines give
    # the same swing frequencies (FID equal to 4 decimals on the samples), so
    # the calibrated datasheet does not depend on the choice.
    p.add_argument("--backend", choices=("pybullet", "mujoco"), default="mujoco",
                   help="physics engine (default mujoco: the faster one for designs)")
    add_replay_arguments(p, backend=False)
    p.add_argument("--design", choices=tuple(DESIGNS), default="lhs",
                   help="design of experiments: lhs (Latin hypercube, default) or factorial (full factorial)")
    p.add_argument("--runs", type=int, default=None, metavar="N",
                   help=f"Latin hypercube size (default {DEFAULT_RUNS_PER_FACTOR} per factor)")
    p.add_argument("--levels", type=int, default=None, metavar="L",
                   help="levels of every factor in a factorial design (default: the factor file's, 3); "
                        f"a factorial may have at most {MAX_FACTORIAL_RUNS} runs")
    p.add_argument("--refine", type=int, default=None, metavar="N",
                   help=f"refinement budget in evaluations, 0 for none (default {DEFAULT_REFINE_PER_FACTOR} per factor)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: one per available core; 1 runs in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the evaluations on a dask.distributed scheduler (tcp://host:8786) instead; "
                        "the log files must be readable at the same paths on its workers")
    p.add_argument("--factors", type=Path, default=None, metavar="FILE.toml",
                   help="calibration factors (default: grabtwin/calibrate/default_factors.toml)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the Latin hypercube (default 0)")
    p.add_argument("--fresh", action="store_true",
                   help="discard DIR/runs.sqlite and start over (needed when the inputs changed)")
    p.set_defaults(func=cmd_calibrate)


# --- inputs ---------------------------------------------------------------------
def _check_count(name: str, value: int | None, minimum: int) -> None:
    if value is not None and value < minimum:
        raise CalibrateInputError(f"{name} must be >= {minimum} (got {value})")


def resolve_factors(datasheet, factors_path: Path | None, hydraulics: str, levels: int | None):
    """(factors, dropped): the calibration factors for this replay mode.

    Factors that the replay cannot see (hydraulic-only keys with ideal
    drives) are dropped, from the defaults and from a factor file alike (the
    command says which): their "calibrated" values would be whatever the
    best design point happened to draw. A file left with no factor is an error.
    """
    from grabtwin.calibrate.factors import default_factors, load_factors
    from grabtwin.calibrate.objective import factors_unused_by

    source = str(factors_path) if factors_path is not None else "grabtwin/calibrate/default_factors.toml"
    given = load_factors(factors_path, datasheet) if factors_path is not None else default_factors(datasheet)
    dropped = factors_unused_by(given, hydraulics)
    factors = tuple(f for f in given if f not in dropped)
    if not factors:
        raise CalibrateInputError(
            f"{source}: every factor ({', '.join(f.key for f in given)}) cannot change the fidelity "
            f"with --hydraulics {hydraulics} (read only by the hydraulic FMUs, or the carriage with an ideal slew "
            f"drive); use --hydraulics full or other factors"
        )
    if levels is not None:
        factors = tuple(dataclasses.replace(f, levels=levels) for f in factors)
    return factors, dropped


def _design_size(design: str, factors, runs: int | None, levels: int | None) -> int | None:
    """The Latin hypercube's run count (None for a factorial, whose size the levels give)."""
    if design == "factorial":
        if runs is not None:
            raise CalibrateInputError(
                "--runs sets the size of a Latin hypercube; a factorial has levels^factors runs (use --levels)"
            )
        count = math.prod(f.levels for f in factors)
        if count > MAX_FACTORIAL_RUNS:
            per = sorted({f.levels for f in factors})
            raise CalibrateInputError(
                f"a full factorial of {len(factors)} factors at {'/'.join(map(str, per))} levels has {count} runs, "
                f"more than {MAX_FACTORIAL_RUNS}; use --levels 2 ({2 ** len(factors)} runs), fewer factors "
                "(--factors) or --design lhs"
            )
        return None
    if levels is not None:
        raise CalibrateInputError("--levels applies to --design factorial only (a Latin hypercube has --runs points)")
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
        "timestep_s": options.timestep_s,
        "tracking_bandwidth_hz": options.tracking_bandwidth_hz,
        "model": dataclasses.asdict(options.model),
        "fmu_mappings": {"slew": _file_sha256(options.fmus.slew), "luff": _file_sha256(options.fmus.luff)},
    }
    return calibration_key(
        datasheet_values=flat_values(datasheet), log_files=log_paths, factors=factors, design=DESIGNS[design],
        runs=runs, seed=seed, backend=options.backend, hydraulics_mode=options.hydraulics, extra=extra,
    )


def _executor(workers: int | None, scheduler: str | None):
    from grabtwin.calibrate.executors import DaskExecutor, LocalProcessExecutor

    if scheduler is not None:
        if workers is not None:
            raise CalibrateInputError("give --workers or --scheduler, not both (dask workers are the scheduler's)")
        try:
            return DaskExecutor(scheduler), f"dask scheduler {scheduler}"
        except ImportError as exc:
            raise CalibrateInputError(str(exc)) from None
        except OSError as exc:
            raise CalibrateInputError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
    n = workers if workers is not None else _default_workers()
    return LocalProcessExecutor(n), f"{n} worker{'s' * (n > 1)}"


# --- progress -------------------------------------------------------------------
class _ProgressBar:
    """tqdm bar on stderr, one tick per recorded evaluation; keeps phase timings."""

    def __init__(self, total: int, done: int) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=done, file=sys.stderr, unit="run", desc="calibrate",
                        dynamic_ncols=True, leave=True)
        self.count: dict[str, int] = {}
        self.last: dict[str, float] = {}

    def __call__(self, p) -> None:
        now = time.perf_counter()
        phase = "design" if p.phase in ("initial", "doe") else p.phase
        self.count[phase] = self.count.get(phase, 0) + 1
        self.last[phase] = now
        self.bar.update(1)
        if p.best_fid is not None:
            self.bar.set_postfix_str(f"{p.phase}, best FID {p.best_fid:.4f}", refresh=False)

    def close(self) -> None:
        self.bar.close()


# --- the command ----------------------------------------------------------------
def cmd_calibrate(args) -> int:
    from grabtwin.calibrate.calibration import CalibrationError, run_calibration
    from grabtwin.calibrate.objective import ReplayObjective
    from grabtwin.calibrate.store import RunStore, StoreError
    from grabtwin.cli import replay_options
    from grabtwin.io.datasheet import flat_values, load_datasheet

    _check_count("--runs", args.runs, 1)
    _check_count("--levels", args.levels, 2)
    _check_count("--refine", args.refine, 0)
    _check_count("--workers", args.workers, 1)
    _check_count("--seed", args.seed, 0)

    datasheet = load_datasheet(args.datasheet)
    log_paths = [Path(p) for p in args.logs]
    seen: dict[str, Path] = {}
    for p in log_paths:
        if not p.is_file():
            raise FileNotFoundError(2, "no such log file", str(p))
        digest = _file_sha256(p)
        if digest in seen:
            raise CalibrateInputError(f"{p}: the same recording as {seen[digest]} (given twice)")
        seen[digest] = p
    options = replay_options(args)
    objective = ReplayObjective(datasheet, tuple(str(p) for p in log_paths), options)
    recorded = objective.recorded()  # reads and analyses the logs here: bad logs fail now, not in every run

    factors, dropped = resolve_factors(datasheet, args.factors, args.hydraulics, args.levels)
    runs = _design_size(args.design, factors, args.runs, args.levels)
    refine = args.refine if args.refine is not None else DEFAULT_REFINE_PER_FACTOR * len(factors)
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise CalibrateInputError(f"--out {out}: exists and is not a directory")
    key = _store_key(datasheet, log_paths, factors, args.design, runs, args.seed, options, objective)
    executor, executor_label = _executor(args.workers, args.scheduler)
    out.mkdir(parents=True, exist_ok=True)
    store_path = out / "runs.sqlite"
    try:
        store = RunStore(store_path, key, start_over=args.fresh)
    except StoreError as exc:
        executor.close()
        raise CalibrateInputError(f"{exc} Rerun with --fresh to discard the stored runs, or use another --out.") from None
    if dropped:
        print(f"grabtwin calibrate: note: {len(dropped)} factor(s) cannot change the fidelity with "
              f"--hydraulics {args.hydraulics} (read only by the FMUs, or the carriage with an ideal slew drive) "
              f"and stay at the datasheet value: "
              f"{', '.join(f.key for f in dropped)}", file=sys.stderr)

    n_design = (1 + (runs if runs is not None else math.prod(f.levels for f in factors)))
    resumed = store.count()
    sim_s_per_run = sum(float(r.log.time[-1] - r.log.time[0]) for r in recorded)
    print(f"calibrating {len(factors)} factor(s) against {len(recorded)} log(s) "
          f"({', '.join(r.name for r in recorded)}): {options.backend}, hydraulics {options.hydraulics}, "
          f"{args.design} {n_design - 1} runs + refinement {refine}, {executor_label}"
          + (f"; resuming {resumed} stored run(s)" if resumed else ""), flush=True)
    bar = _ProgressBar(n_design + refine, min(resumed, n_design + refine))
    t0 = time.perf_counter()
    try:
        with store, executor:
            outcome = run_calibration(
                objective, factors, flat_values(datasheet), store=store, design=DESIGNS[args.design],
                runs=runs, seed=args.seed, executor=executor, refine_evaluations=refine,
                refine_starts=REFINE_STARTS, progress=bar,
            )
            records = store.completed_runs()
    except StoreError as exc:
        raise CalibrateInputError(f"{exc} Rerun with --fresh to discard the stored runs, or use another --out.") from None
    except KeyboardInterrupt:
        print(f"grabtwin calibrate: interrupted; {store_path} keeps the finished runs, rerun the same command "
              "to resume", file=sys.stderr)
        return 130
    except CalibrationError as exc:
        print(f"grabtwin calibrate: failed: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 1
    finally:
        bar.close()
    wall = time.perf_counter() - t0

    from grabtwin.calibrate.report import summary_text, write_outputs

    result = write_outputs(
        out=out, datasheet=datasheet, objective=objective, recorded=recorded, factors=factors,
        outcome=outcome, records=records, settings={
            "datasheet": str(args.datasheet), "logs": [str(p) for p in log_paths], "backend": options.backend,
            "hydraulics": options.hydraulics, "design": args.design, "design_runs": n_design - 1,
            "seed": args.seed, "refine_budget": refine, "executor": executor_label,
            "factors_file": None if args.factors is None else str(args.factors),
            "dropped_factors": [f.key for f in dropped],
        },
        timing=_timing(bar, t0, wall, outcome, sim_s_per_run),
    )
    print(summary_text(result, factors))
    return 0


def _timing(bar: _ProgressBar, t0: float, wall: float, outcome, sim_s_per_run: float) -> dict[str, Any]:
    """Wall times of this invocation and the design's throughput (simulated s per wall s).

    Only evaluations executed by this invocation count (a resumed design did
    part of its work earlier); the design's wall time runs from the start of
    the calibration, worker start-up included, to its last result.
    """
    design_n = bar.count.get("design", 0)
    design_wall = bar.last["design"] - t0 if design_n else None
    refine_wall = bar.last["refine"] - bar.last.get("design", t0) if bar.count.get("refine") else None
    return {
        "wall_s": wall,
        "runs_executed_now": outcome.executed_now,
        "simulated_s_per_run": sim_s_per_run,
        "design_runs_executed_now": design_n,
        "design_wall_s": design_wall,
        "design_throughput_sim_s_per_wall_s": design_n * sim_s_per_run / design_wall if design_wall else None,
        "refine_runs_executed_now": bar.count.get("refine", 0),
        "refine_wall_s": refine_wall,
    }
