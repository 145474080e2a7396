"""Executors: results as they finish, exceptions returned not raised, worker crashes isolated."""

from __future__ import annotations

import os

import pytest

from grabtwin.calibrate.executors import (
    DaskExecutor,
    LocalProcessExecutor,
    WorkerCrashed,
    WorkerInitError,
)


def _square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is unlucky")
    return x * x


def _square_or_crash(x: int) -> tuple[int, int]:
    if x == 5:
        os._exit(7)  # what a segfault in native simulator code looks like to the pool
    return x * x, os.getpid()


class _Counter:
    """Stateful callable: shows whether it is installed once per worker or shipped per item."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, x: int) -> tuple[int, int]:
        self.calls += 1
        return os.getpid(), self.calls


def _refuse_to_load(reason: str):
    raise ImportError(reason)


class _LoadsNowhere:
    """Pickles fine here, cannot be unpickled (like an objective whose module a worker cannot import)."""

    def __reduce__(self):
        return _refuse_to_load, ("No module named 'simulator_plugin'",)

    def __call__(self, x):
        return x


def _check_square_or_fail(pairs):
    results = dict(pairs)
    assert sorted(results) == list(range(8))
    for x, r in results.items():
        if x == 3:
            assert isinstance(r, ValueError) and "unlucky" in str(r)
        else:
            assert r == x * x


def test_in_process_executor_returns_exceptions():
    _check_square_or_fail(LocalProcessExecutor(1).map_unordered(_square_or_fail, range(8)))


def test_process_pool_returns_exceptions_and_isolates_a_crashing_item():
    with LocalProcessExecutor(2) as ex:
        _check_square_or_fail(ex.map_unordered(_square_or_fail, range(8)))
        results = dict(ex.map_unordered(_square_or_crash, range(10)))
        assert sorted(results) == list(range(10))
        # Only the item that kills its worker is reported; the items that were
        # in flight with it are rerun and succeed.
        assert isinstance(results[5], WorkerCrashed)
        assert all(results[x][0] == x * x for x in range(10) if x != 5)
        # The pool is usable after the crash.
        assert dict(ex.map_unordered(_square_or_fail, [4]))[4] == 16


def test_process_pool_installs_the_callable_once_per_worker():
    with LocalProcessExecutor(2) as ex:
        counter = _Counter()
        calls_by_pid: dict[int, list[int]] = {}
        for _ in range(2):  # reused across map calls (refinement calls map once per round)
            for _, (pid, calls) in ex.map_unordered(counter, range(6)):
                calls_by_pid.setdefault(pid, []).append(calls)
        assert 1 <= len(calls_by_pid) <= 2
        # Per-worker call counts run 1, 2, 3, ...: the same instance persists in each worker.
        for calls in calls_by_pid.values():
            assert sorted(calls) == list(range(1, len(calls) + 1))
        assert sum(len(c) for c in calls_by_pid.values()) == 12
    assert counter.calls == 0  # the caller's instance is never called


def test_unpicklable_callable_is_refused_up_front():
    with LocalProcessExecutor(2) as ex:
        with pytest.raises(TypeError, match="must be picklable"):
            list(ex.map_unordered(lambda x: x, range(3)))


def test_worker_that_cannot_load_the_callable_stops_the_map():
    # Every item would fail alike; recording them all as failed runs would hide the cause.
    with LocalProcessExecutor(2) as ex:
        with pytest.raises(WorkerInitError, match="simulator_plugin"):
            list(ex.map_unordered(_LoadsNowhere(), range(4)))


def test_dask_executor_on_a_local_cluster():
    # distributed is in the test extras: missing, this test fails (never skips).
    import distributed

    with distributed.LocalCluster(
        n_workers=1, processes=False, threads_per_worker=2, dashboard_address=None
    ) as cluster:
        with DaskExecutor(cluster.scheduler_address) as ex:
            _check_square_or_fail(ex.map_unordered(_square_or_fail, range(8)))
            assert list(ex.map_unordered(_square_or_fail, [])) == []
    with pytest.raises(ValueError, match="exactly one"):
        DaskExecutor()
