"""Real-time scheduling for ``grabtwin live --realtime [PRIORITY] [--cpu N]``.

Onboard, the twin is what must not be disturbed: the industrial PC runs its
loop at a real-time priority. :func:`apply_realtime` is called by the
command in the thread that then runs :func:`grabtwin.live.runtime.run_live`
(the main thread: it receives, steps the twin and publishes), before the
runtime starts:

- ``SCHED_FIFO`` at PRIORITY (1-99, default 50) for that thread, with
  ``SCHED_RESET_ON_FORK``: the threads it starts afterwards (the recorder's
  writer) and any child process run at normal
  priority, so they never take the core from the stepping. Threads that
  were there before (numpy's BLAS pool) keep normal priority too.
- Memory locked: ``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``. The
  pages the process has touched stay resident and those it touches later
  are locked as they are touched: no page of the twin's code or data is
  paged out and faulted back in under memory pressure. ONFAULT keeps it
  cheap (~8 ms, resident memory unchanged); without it MCL_CURRENT faults in
  every mapping the process has reserved (+310 MB resident, 0.12 s, for the
  live twin on PyBullet) and MCL_FUTURE every later one (each thread's 8 MB
  stack), which buys nothing the loop needs. Where the kernel has no
  MCL_ONFAULT (before Linux 4.4) memory is not locked, and
  :attr:`Realtime.memory_locked` says so.
- BLAS single-threaded (threadpoolctl, and ``OPENBLAS_NUM_THREADS=1`` for
  a BLAS loaded later): a multi-threaded OpenBLAS call hands part of the
  work to its worker thread and waits for it spinning on sched_yield, which
  under SCHED_FIFO never lets a normal-priority worker on the same core
  run. Measured (numpy's and scipy's OpenBLAS, a worker each, pinned with
  the twin): the first sample took 1.06 s instead of 0.07 s, until the
  kernel's real-time throttling let the worker run, and 80 of the next
  500 samples were overruns.
- ``--cpu N`` (:func:`pin_thread`): that thread pinned to core N, and with
  it the threads it starts (they inherit it).

A ``SCHED_FIFO`` thread that never blocks starves everything of lower
priority on its core. The runtime's loop does block: when no datagram waits
it sleeps in the socket's receive (at most ``runtime.MAX_WAIT_S``, 50 ms,
then it checks the stop and the publish time), so a twin that keeps up with
the stream leaves its core free between samples. One that cannot keep up (a
stream faster than it steps) runs flat out through the samples waiting for
it until it has caught up; the kernel's real-time throttling
(/proc/sys/kernel/sched_rt_runtime_us, by default 95 % of each second) still
leaves the rest of that core to the others.

Not permitted (no root, no ``CAP_SYS_NICE``, ``RLIMIT_RTPRIO`` below the
priority; for the memory ``RLIMIT_MEMLOCK`` below the process's size and no
``CAP_IPC_LOCK``) raises :class:`grabtwin.cli_args.BadInput` naming the
option and the problem: the command exits 2, it never runs without it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import resource
from dataclasses import dataclass

from grabtwin.cli_args import BadInput

__all__ = ["DEFAULT_PRIORITY", "Realtime", "apply_realtime", "pin_thread", "priority_range"]

DEFAULT_PRIORITY = 50
# <sys/mman.h> on Linux (all architectures grabtwin runs on).
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4


def priority_range() -> tuple[int, int]:
    """The SCHED_FIFO priorities this kernel has (1-99 on Linux)."""
    if not hasattr(os, "SCHED_FIFO"):
        return (1, 99)
    return os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)


@dataclass(frozen=True)
class Realtime:
    """What :func:`apply_realtime` set."""

    priority: int
    memory_locked: bool


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


def _lock_memory() -> bool:
    """mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT); False where the
    kernel has no MCL_ONFAULT (EINVAL), BadInput where it is not permitted."""
    libc = _libc()
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
        return True
    err = ctypes.get_errno()
    if err == errno.EINVAL:  # a kernel before 4.4: no MCL_ONFAULT
        return False
    soft, _hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft / (1 << 20):g} MiB"
    raise BadInput(f"--realtime: cannot lock the twin's memory (mlockall): {os.strerror(err)} "
                   f"(needs CAP_IPC_LOCK or RLIMIT_MEMLOCK above the process's size; this one's is {limit})")


def apply_realtime(priority: int = DEFAULT_PRIORITY, *, lock_memory: bool = True) -> Realtime:
    """Put the calling thread under SCHED_FIFO at ``priority`` (threads and
    processes it starts later: normal priority), make BLAS single-threaded
    and lock the process's memory; BadInput (one line naming --realtime) where either is not
    permitted or the platform has no SCHED_FIFO."""
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
        raise BadInput("--realtime: this platform has no SCHED_FIFO (os.sched_setscheduler): Linux only")
    low, high = priority_range()
    if not low <= priority <= high:
        raise BadInput(f"--realtime {priority}: the priority must be {low}-{high}")
    policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except OSError as exc:
        soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
        limit = "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
        why = exc.strerror or str(exc)
        raise BadInput(f"--realtime {priority}: cannot run under SCHED_FIFO: {why} (needs root, "
                       f"CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority}; this process's RLIMIT_RTPRIO is {limit})") \
            from None
    _single_threaded_blas()
    locked = _lock_memory() if lock_memory else False
    return Realtime(priority=priority, memory_locked=locked)


def _single_threaded_blas() -> None:
    """Every BLAS loaded (numpy's, scipy's) to one thread, and any loaded later."""
    from threadpoolctl import threadpool_limits

    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    threadpool_limits(limits=1, user_api="blas")


def pin_thread(cpu: int) -> None:
    """Pin the calling thread to core ``cpu``; the threads it starts later
    inherit it, those already there (the BLAS pools' idle workers) stay
    where they may run. BadInput where the process may not use that core."""
    if not hasattr(os, "sched_setaffinity"):
        raise BadInput("--cpu: this platform has no os.sched_setaffinity: Linux only")
    allowed = os.sched_getaffinity(0)
    if cpu not in allowed:
        raise BadInput(f"--cpu {cpu}: not one of the cores this process may run on "
                       f"({','.join(map(str, sorted(allowed)))})")
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:
        raise BadInput(f"--cpu {cpu}: cannot pin the twin's thread there: {exc.strerror or exc}") from None
