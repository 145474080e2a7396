"""Pluggable parallel execution of calibration evaluations.

An executor runs one picklable callable over many items and yields
``(item, result)`` pairs as they finish, in completion order; an exception
raised by the callable is yielded in place of the result (never raised), so a
failing simulation is recorded as failed and the design goes on.

* ``LocalProcessExecutor(workers)``: worker processes on this machine
  (``spawn`` start method: the simulators hold native state and threads that
  ``fork`` would copy half-initialised). ``workers=1`` runs in the calling
  process, for debugging with breakpoints and tracebacks.
* ``DaskExecutor(scheduler_address)``: a dask.distributed cluster; imported
  lazily so that the package works without ``distributed`` installed.
"""

from __future__ import annotations

import multiprocessing
import pickle
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol, TypeVar

__all__ = ["DaskExecutor", "Executor", "LocalProcessExecutor", "WorkerCrashed", "WorkerInitError"]

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[tuple[T, R | BaseException]]:
        """Run fn on every item; yield (item, result or the exception fn raised) as each finishes."""
        ...


class WorkerCrashed(RuntimeError):
    """The worker process died while running this item (segfault, os._exit, out of memory, ...)."""


def _pickled(fn: Callable[..., Any]) -> bytes:
    # A callable that does not pickle would make every item "fail" one by one
    # and end up recorded as failed runs; it is a programming error, raise it once.
    try:
        return pickle.dumps(fn)
    except Exception as exc:
        raise TypeError(
            f"the function given to the executor must be picklable (a module-level function or an "
            f"instance of a module-level class), got {fn!r}: {exc}"
        ) from None


# The callable is shipped once per worker process (pool initializer) instead of
# with every item: an objective can then keep what it loads or builds (logs,
# compiled models, FMU instances) in its own attributes for the worker's life.
# This is per-process state of pool workers only, never of the calling process.
_worker_fn: Callable[[Any], Any] | None = None
_worker_init_error: str | None = None


class WorkerInitError(RuntimeError):
    """A worker process could not load the function; every item would fail alike, so it is raised."""


def _install_worker_fn(fn_bytes: bytes) -> None:
    global _worker_fn, _worker_init_error
    try:
        _worker_fn = pickle.loads(fn_bytes)
    except BaseException as exc:
        # Raising here would only show as "process terminated abruptly", like a crash.
        _worker_init_error = f"{type(exc).__name__}: {exc}"


def _call_worker_fn(item: Any) -> Any:
    if _worker_fn is None:
        raise WorkerInitError(
            "executor worker could not load the function (is its module importable in a fresh "
            f"interpreter?): {_worker_init_error}"
        )
    return _worker_fn(item)


class LocalProcessExecutor:
    """Process pool on this machine; ``workers=1`` runs in-process.

    The pool is started on first use and reused across ``map_unordered``
    calls (refinement calls it once per optimiser round; a spawn start costs
    about a second). Use as a context manager or call ``close()``.

    A worker that dies (native crash in a simulator) breaks a
    ProcessPoolExecutor for every item in flight. The pool is then restarted
    and the items that were in flight are rerun one at a time, so that only
    the item that really kills its worker is reported, as ``WorkerCrashed``.
    """

    def __init__(self, workers: int, *, max_tasks_per_child: int | None = None) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.workers = workers
        self.max_tasks_per_child = max_tasks_per_child
        self._pool: ProcessPoolExecutor | None = None
        self._pool_fn: bytes | None = None

    def _get_pool(self, fn_bytes: bytes) -> ProcessPoolExecutor:
        if self._pool is not None and self._pool_fn != fn_bytes:
            self._restart_pool()  # another function: its workers must be initialised anew
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_install_worker_fn,
                initargs=(fn_bytes,),
                max_tasks_per_child=self.max_tasks_per_child,
            )
            self._pool_fn = fn_bytes
        return self._pool

    def _restart_pool(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
            self._pool_fn = None

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[tuple[T, R | BaseException]]:
        if self.workers == 1:
            return self._map_in_process(fn, items)
        return self._map_pool(_pickled(fn), items)

    @staticmethod
    def _map_in_process(fn: Callable[[T], R], items: Iterable[T]) -> Iterator[tuple[T, R | BaseException]]:
        for item in items:
            try:
                result: R | BaseException = fn(item)
            except Exception as exc:  # KeyboardInterrupt/SystemExit still stop the calibration
                result = exc
            yield item, result

    def _map_pool(self, fn_bytes: bytes, items: Iterable[T]) -> Iterator[tuple[T, Any]]:
        pending: Iterator[T] = iter(items)
        suspects: deque[T] = deque()  # in flight when a worker died: rerun alone
        unsent: deque[T] = deque()  # refused by a pool that broke before they started
        in_flight: dict[Future, T] = {}
        # Keep the queue short: items not yet started are lost anyway when the
        # process is killed, and a short queue lets results stream to the store.
        window = 2 * self.workers
        exhausted = False
        try:
            while True:
                if suspects:
                    item = suspects.popleft()
                    future = self._get_pool(fn_bytes).submit(_call_worker_fn, item)
                    try:
                        yield item, future.result()
                    except BrokenProcessPool:
                        self._restart_pool()
                        yield item, WorkerCrashed(f"worker process died while running {item!r}")
                    except WorkerInitError:
                        raise
                    except Exception as exc:
                        yield item, exc
                    continue
                while len(in_flight) < window:
                    if unsent:
                        item = unsent.popleft()
                    elif exhausted:
                        break
                    else:
                        try:
                            item = next(pending)
                        except StopIteration:
                            exhausted = True
                            break
                    try:
                        in_flight[self._get_pool(fn_bytes).submit(_call_worker_fn, item)] = item
                    except BrokenProcessPool:
                        # A worker died while we were busy with results; the item never
                        # started. The in-flight futures report the break below.
                        unsent.appendleft(item)
                        if not in_flight:
                            self._restart_pool()
                        break
                if not in_flight:
                    if unsent:
                        continue
                    return
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                broken = False
                for future in done:
                    item = in_flight.pop(future)
                    exc = future.exception()
                    if isinstance(exc, WorkerInitError):
                        raise exc
                    if isinstance(exc, BrokenProcessPool):
                        suspects.append(item)
                        broken = True
                    elif exc is not None:
                        yield item, exc
                    else:
                        yield item, future.result()
                if broken:
                    # Every other item in flight fails the same way; collect them all.
                    for future in list(in_flight):
                        suspects.append(in_flight.pop(future))
                    self._restart_pool()
        finally:
            for future in in_flight:
                future.cancel()

    def close(self) -> None:
        self._restart_pool()

    def __enter__(self) -> LocalProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DaskExecutor:
    """Evaluations on a dask.distributed cluster.

    Give the scheduler address ("tcp://host:8786") or an existing
    ``distributed.Client``. A worker that dies is handled by dask itself (the
    task is retried on another worker, then fails with KilledWorker, which is
    yielded like any other exception).
    """

    def __init__(self, scheduler_address: str | None = None, *, client: Any = None) -> None:
        if (scheduler_address is None) == (client is None):
            raise ValueError("give exactly one of scheduler_address or client")
        try:
            import distributed
        except ImportError:
            raise ImportError(
                "DaskExecutor needs dask.distributed: pip install 'grabtwin[dask]' (or `distributed`)"
            ) from None
        self._distributed = distributed
        self._owns_client = client is None
        self.client = distributed.Client(scheduler_address) if client is None else client

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[tuple[T, R | BaseException]]:
        items = list(items)
        if not items:
            return iter(())
        # pure=False: equal items must still run (no result deduplication by dask).
        futures = [self.client.submit(fn, item, pure=False) for item in items]
        return self._collect(futures, items)

    def _collect(self, futures: list, items: list) -> Iterator[tuple[Any, Any]]:
        item_of = {f.key: item for f, item in zip(futures, items)}
        try:
            for future in self._distributed.as_completed(futures):
                item = item_of[future.key]
                if future.status == "finished":
                    yield item, future.result()
                else:
                    try:
                        exc = future.exception()
                    except BaseException as cancelled:  # cancelled futures raise instead of returning
                        exc = cancelled
                    yield item, exc if exc is not None else RuntimeError(f"dask task {future.status}")
                future.release()
        finally:
            for future in futures:
                if not future.done():
                    future.cancel()

    def close(self) -> None:
        if self._owns_client:
            self.client.close()

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_executor(workers: int, scheduler: str | None, *, option: Callable[[str], str],
                  bad_input: Callable[[str], Exception]) -> tuple[Any, str]:
    """The executor a command's options ask for, and a label for it:
    ``scheduler`` (a Dask scheduler's address) or ``workers`` local
    processes. ``option(name)`` is how the caller spells an option in its
    messages (``--workers`` or ``workers=``); ``bad_input(message)`` the
    exception it raises for bad input. A scheduler given beside an explicit
    worker count is refused by the caller (it alone knows which was given)."""
    if scheduler is not None:
        try:
            return DaskExecutor(scheduler), f"dask scheduler {scheduler}"
        except ImportError as exc:
            raise bad_input(str(exc)) from None
        except OSError as exc:
            raise bad_input(f"{option('scheduler')} {scheduler}: cannot connect: {exc}") from None
    return LocalProcessExecutor(workers), f"{workers} worker{'s' * (workers > 1)}"
