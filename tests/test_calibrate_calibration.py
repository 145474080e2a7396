"""Calibration orchestration: improvement over the design, failures, design guard, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from test_calibrate_analytic import (
    SAMPLE_DATASHEET,
    AnalyticObjective,
    optimum_unit,
    sample_base_values,
    sample_factors,
)

from grabtwin.calibrate.calibration import (
    CalibrationError,
    calibration_key,
    run_calibration,
)
from grabtwin.calibrate.executors import LocalProcessExecutor
from grabtwin.calibrate.store import RunStore, StoreError

TESTS_DIR = Path(__file__).resolve().parent
SAMPLE_LOG = SAMPLE_DATASHEET.with_suffix(".csv")

# The resume scenario: small enough for subprocesses to stay fast.
CASE = {"n_factors": 3, "runs": 10, "seed": 3, "refine_evaluations": 24, "refine_starts": 2}


def _key(factors, runs, seed, design="lhs"):
    return calibration_key(
        datasheet_values=sample_base_values(),
        log_files=[SAMPLE_LOG],
        factors=factors,
        design=design,
        runs=runs,
        seed=seed,
        backend="analytic",
        hydraulics_mode="none",
    )


def run_case(store_path, side_channel=None, tag="", kill_at=None, workers=1, sleep_s=0.0, executor=None):
    """One calibration of the resume scenario (also run by the subprocess script below)."""
    factors = sample_factors(CASE["n_factors"])
    objective = AnalyticObjective(factors, side_channel=side_channel, tag=tag, kill_at=kill_at, sleep_s=sleep_s)
    local = LocalProcessExecutor(workers)
    with RunStore(store_path, _key(factors, CASE["runs"], CASE["seed"])) as store, local:
        return run_calibration(
            objective,
            factors,
            sample_base_values(),
            store=store,
            design="lhs",
            runs=CASE["runs"],
            seed=CASE["seed"],
            executor=executor if executor is not None else local,
            refine_evaluations=CASE["refine_evaluations"],
            refine_starts=CASE["refine_starts"],
        )


def outcome_doc(outcome) -> dict:
    doc = asdict(outcome)
    doc.pop("executed_now")
    return json.loads(json.dumps(doc))


# The main guard matters: spawned pool workers import the main script.
_SCRIPT = """
import json, sys
sys.path.insert(0, {tests!r})
from test_calibrate_calibration import outcome_doc, run_case

if __name__ == "__main__":
    args = json.loads(sys.argv[1])
    out = args.pop("out")
    outcome = run_case(**args)
    open(out, "w").write(json.dumps(outcome_doc(outcome)))
"""


def _start_case(tmp_path, **kwargs) -> subprocess.Popen:
    script = tmp_path / "run_case.py"
    script.write_text(_SCRIPT.format(tests=str(TESTS_DIR)))
    args = json.dumps({k: str(v) if isinstance(v, Path) else v for k, v in kwargs.items()})
    # Own process group: a kill takes the pool workers with it, like a killed job.
    return subprocess.Popen(
        [sys.executable, str(script), args],
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        cwd=str(tmp_path),
    )


def _stored_hashes(store_path) -> list[str]:
    conn = sqlite3.connect(f"file:{store_path}?mode=ro", uri=True)
    try:
        return [h for (h,) in conn.execute("SELECT param_hash FROM runs")]
    finally:
        conn.close()


def _executions(side_channel) -> list[tuple[str, str]]:
    return [tuple(line.split()) for line in Path(side_channel).read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted calibration of the resume scenario."""
    path = tmp_path_factory.mktemp("reference") / "runs.sqlite"
    outcome = run_case(path)
    return outcome_doc(outcome), outcome


# --- behaviour ---------------------------------------------------------------
def test_refinement_improves_on_design_and_reaches_known_optimum(tmp_path):
    factors = sample_factors(4)
    objective = AnalyticObjective(factors)
    base = sample_base_values()
    events = []
    with RunStore(tmp_path / "runs.sqlite", _key(factors, 20, 1)) as store:
        out = run_calibration(
            objective, factors, base, store=store, runs=20, seed=1,
            refine_evaluations=400, refine_starts=2, progress=events.append,
        )
        stored = store.completed_runs()
    # Initial FID: the objective at the ballpark values, stored as phase 'initial'.
    ballpark = {f.key: base[f.key] for f in factors}
    assert out.initial_parameters == ballpark
    assert out.initial_fid == objective(ballpark)[0]
    assert stored[0].phase == "initial" and stored[0].fid == out.initial_fid
    assert out.best_phase == "refine"
    assert out.best_fid > out.doe_best_fid
    # Near u*, 1 - FID ~ q = z^T M z >= 0.6 |z|^2 with z = du / 0.35. Nelder-Mead
    # stops at fatol = 1e-6 in FID, so |du| <~ 0.35 * sqrt(1e-6 / 0.6) = 4.5e-4.
    u = np.array([f.to_unit(out.best_parameters[f.key]) for f in factors])
    assert np.max(np.abs(u - optimum_unit(4))) < 1e-3
    assert out.best_fid > 1 - 2e-6
    assert out.runs_done == len(stored) == 1 + 20 + out.refine_runs
    assert 0 < out.refine_runs <= 400 and out.runs_failed == 0
    assert sum(s.evaluations for s in out.refine_starts) >= out.refine_runs
    # One progress report per evaluation, per-phase counts rising to the totals.
    assert len(events) == out.runs_done == out.executed_now
    doe_events = [e for e in events if e.phase == "doe"]
    assert [e.done for e in doe_events] == list(range(1, 21)) and doe_events[-1].total == 20
    assert events[-1].best_fid == out.best_fid


def test_failed_runs_are_recorded_and_the_design_goes_on(tmp_path):
    factors = sample_factors(3)
    objective = AnalyticObjective(factors, fail_above=0.7)
    with RunStore(tmp_path / "runs.sqlite", _key(factors, 30, 5)) as store, LocalProcessExecutor(2) as ex:
        out = run_calibration(
            objective, factors, sample_base_values(), store=store, runs=30, seed=5,
            executor=ex, refine_evaluations=30,
        )
        doe = store.completed_runs("doe")
    assert len(doe) == 30
    failed = [r for r in doe if r.status == "failed"]
    # LHS: one point per stratum of u0, so exactly the 9 strata above 0.7 (21..29 of 30) fail.
    assert len(failed) == sum(factors[0].to_unit(r.parameters[factors[0].key]) > 0.7 for r in doe) == 9
    for r in failed:
        assert "FloatingPointError: simulated divergence" in r.error and r.fid is None
    assert out.runs_failed >= 9
    assert factors[0].to_unit(out.best_parameters[factors[0].key]) <= 0.7


def test_all_runs_failing_is_an_error(tmp_path):
    factors = sample_factors(2)
    objective = AnalyticObjective(factors, fail_above=-1.0)
    with RunStore(tmp_path / "runs.sqlite", _key(factors, 4, 0)) as store:
        with pytest.raises(CalibrationError, match="all 5 evaluations failed; first error: FloatingPointError"):
            run_calibration(objective, factors, sample_base_values(), store=store, runs=4, seed=0)


def test_worker_crash_is_recorded_as_failed_run(tmp_path):
    factors = sample_factors(2)
    objective = AnalyticObjective(factors, crash_above=0.8)
    with RunStore(tmp_path / "runs.sqlite", _key(factors, 10, 2)) as store, LocalProcessExecutor(2) as ex:
        out = run_calibration(objective, factors, sample_base_values(), store=store, runs=10, seed=2, executor=ex)
        doe = store.completed_runs("doe")
    crashed = [r for r in doe if r.status == "failed"]
    assert len(crashed) == 2 and all("WorkerCrashed" in r.error for r in crashed)  # strata 8, 9 of 10
    assert out.doe_runs == 10 and out.runs_failed == 2


def test_other_design_in_the_same_store_is_refused(tmp_path):
    factors = sample_factors(2)
    objective = AnalyticObjective(factors)
    path = tmp_path / "runs.sqlite"
    with RunStore(path, _key(factors, 6, 1)) as store:
        run_calibration(objective, factors, sample_base_values(), store=store, runs=6, seed=1)
    # A different seed with a correct key: refused on opening.
    with pytest.raises(StoreError, match="differing entries: design"):
        RunStore(path, _key(factors, 6, 2))
    # A caller whose key forgot the design is still refused by the design guard.
    with RunStore(path, _key(factors, 6, 1)) as store:
        with pytest.raises(StoreError, match="another design"):
            run_calibration(objective, factors, sample_base_values(), store=store, runs=6, seed=2)
    # Starting over is allowed.
    with RunStore(path, _key(factors, 6, 2), start_over=True) as store:
        out = run_calibration(objective, factors, sample_base_values(), store=store, runs=6, seed=2)
        assert out.runs_done == 7


def test_rerun_of_finished_calibration_executes_nothing(tmp_path, reference):
    path = tmp_path / "runs.sqlite"
    first = run_case(path)
    again = run_case(path)
    assert again.executed_now == 0 and first.executed_now == first.runs_done
    assert outcome_doc(first) == outcome_doc(again) == reference[0]


def test_result_does_not_depend_on_the_executor(tmp_path, reference):
    # distributed is in the test extras: missing, this test fails (never skips).
    import distributed

    from grabtwin.calibrate.executors import DaskExecutor

    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=2, dashboard_address=None) as cluster:
        with DaskExecutor(cluster.scheduler_address) as ex:
            out = run_case(tmp_path / "runs.sqlite", executor=ex)
    assert outcome_doc(out) == reference[0]


# --- resume after SIGKILL ----------------------------------------------------
@pytest.mark.parametrize(
    "kill_at",
    [5, 1 + CASE["runs"] + 7],  # killed in the design / in the refinement
    ids=["killed-in-design", "killed-in-refinement"],
)
def test_resume_after_sigkill_repeats_no_run(tmp_path, reference, kill_at):
    store_path, side = tmp_path / "runs.sqlite", tmp_path / "executions.txt"
    # In-process executor: the objective SIGKILLs the calibration process itself
    # when it starts its (kill_at + 1)-th evaluation, a deterministic crash point.
    proc = _start_case(tmp_path, store_path=store_path, side_channel=side, tag="first", kill_at=kill_at, out=tmp_path / "o1.json")
    output = proc.communicate(timeout=60)[0].decode()
    assert proc.returncode == -signal.SIGKILL, output
    stored_at_kill = _stored_hashes(store_path)
    assert len(stored_at_kill) == kill_at

    proc = _start_case(tmp_path, store_path=store_path, side_channel=side, tag="second", out=tmp_path / "o2.json")
    output = proc.communicate(timeout=60)[0].decode()
    assert proc.returncode == 0, output

    executions = _executions(side)
    hashes = [h for _, h in executions]
    # Every run executed exactly once over both processes; nothing stored was redone.
    assert len(hashes) == len(set(hashes))
    assert set(hashes) == set(_stored_hashes(store_path))
    assert not set(stored_at_kill) & {h for tag, h in executions if tag == "second"}
    assert json.loads((tmp_path / "o2.json").read_text()) == reference[0]
    assert len(hashes) == reference[1].runs_done


def test_resume_after_sigkill_of_parallel_run(tmp_path, reference):
    store_path, side = tmp_path / "runs.sqlite", tmp_path / "executions.txt"
    proc = _start_case(tmp_path, store_path=store_path, side_channel=side, tag="first", workers=2, sleep_s=0.1,
                       out=tmp_path / "o1.json")
    deadline = time.monotonic() + 60
    stored_at_kill: list[str] = []
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                stored_at_kill = _stored_hashes(store_path)
            except sqlite3.OperationalError:  # not created yet
                pass
            if len(stored_at_kill) >= 6:
                os.killpg(proc.pid, signal.SIGKILL)  # the calibration and its pool workers
                break
            time.sleep(0.02)
    finally:
        output = proc.communicate(timeout=60)[0].decode()
    assert proc.returncode == -signal.SIGKILL, output
    stored_at_kill = _stored_hashes(store_path)  # runs committed before the kill landed
    assert 6 <= len(stored_at_kill) < reference[1].runs_done

    proc = _start_case(tmp_path, store_path=store_path, side_channel=side, tag="second", workers=2,
                       out=tmp_path / "o2.json")
    output = proc.communicate(timeout=60)[0].decode()
    assert proc.returncode == 0, output

    executions = _executions(side)
    second = [h for tag, h in executions if tag == "second"]
    # Nothing that was in the store is executed again ...
    assert not set(stored_at_kill) & set(second)
    assert len(second) == len(set(second))
    # ... and repeats are only runs that finished in a worker but were killed
    # before their result reached the store (at most one per worker).
    repeats = [h for h, n in Counter(h for _, h in executions).items() if n > 1]
    assert len(repeats) <= 2 and not set(repeats) & set(stored_at_kill)
    assert set(_stored_hashes(store_path)) == {h for _, h in executions}
    assert json.loads((tmp_path / "o2.json").read_text()) == reference[0]
