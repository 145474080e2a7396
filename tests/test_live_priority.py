"""``grabtwin live --realtime [PRIORITY] [--cpu N]`` (grabtwin.live.priority):
the twin's stepping thread under SCHED_FIFO, read back from the running
process; bad values and a refusal by the system exit 2 with one line."""

from __future__ import annotations

import errno
import json
import os
import resource
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from conftest import SAMPLE_DIR, ready_line
from grabtwin.cli import main
from grabtwin.io.machine_log import read_log
from grabtwin.live import priority
from grabtwin.live.stream import stream_log

DATASHEET = SAMPLE_DIR / "sample-01-slew90-L05.toml"
LOG = SAMPLE_DIR / "sample-01-slew90-L05.csv"
CLI = [sys.executable, "-m", "grabtwin.cli"]
FIFO = getattr(os, "SCHED_FIFO", None)
RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)


def _fifo_permitted() -> bool:
    """Whether this process may use SCHED_FIFO (tried on a thread that then ends)."""
    if FIFO is None:
        return False
    ok = []

    def probe():
        try:
            os.sched_setscheduler(0, FIFO, os.sched_param(1))
            ok.append(True)
        except OSError:
            pass

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return bool(ok)


needs_fifo = pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO not permitted here (needs root, "
                                                              "CAP_SYS_NICE or RLIMIT_RTPRIO)")


def _live_args(tmp_path: Path, *extra: str) -> list[str]:
    return ["live", str(DATASHEET), "--listen", "127.0.0.1:0", "--out", str(tmp_path / "rec"), *extra]


@pytest.fixture
def no_run(monkeypatch):
    """The runtime must not start: the command refuses before it."""
    import grabtwin.live.runtime as runtime

    def refuse(*_a, **_k):
        raise AssertionError("run_live started")

    monkeypatch.setattr(runtime, "run_live", refuse)


def _one_error_line(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in words:
        assert word in err, err
    return err


@needs_fifo
def test_realtime_takes_effect_in_the_live_process(tmp_path):
    """The live process's stepping (main) thread runs SCHED_FIFO at the
    priority given, pinned to --cpu, memory locked; the threads it started
    (the recorder's writer) at normal priority; and it steps samples."""
    cpu = max(os.sched_getaffinity(0))
    proc = subprocess.Popen([*CLI, *_live_args(tmp_path, "--realtime", "37", "--cpu", str(cpu))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ready_line(proc)
        assert line.startswith("listening on udp://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
        port = int(line.strip().rsplit(":", 1)[1])
        pid = proc.pid
        assert os.sched_getscheduler(pid) & ~RESET_ON_FORK == FIFO
        assert os.sched_getscheduler(pid) & RESET_ON_FORK == RESET_ON_FORK
        assert os.sched_getparam(pid).sched_priority == 37
        assert os.sched_getaffinity(pid) == {cpu}
        status = Path(f"/proc/{pid}/status").read_text()
        locked_kb = int(next(x for x in status.splitlines() if x.startswith("VmLck:")).split()[1])
        assert locked_kb > 0, status
        others = [int(t) for t in os.listdir(f"/proc/{pid}/task") if int(t) != pid]
        assert others  # the recorder's writer at least
        assert all(os.sched_getscheduler(t) == os.SCHED_OTHER for t in others)
        # It steps the twin and yields: a second of the sample at x5 goes through.
        log = read_log(LOG)
        halt = threading.Event()
        player = threading.Thread(target=stream_log, args=(log, ("127.0.0.1", port)),
                                  kwargs={"speed": 5.0, "stop_event": halt}, daemon=True)
        player.start()
        player.join(timeout=1.5)
        halt.set()
        player.join()
        proc.terminate()
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    assert summary["accepted"] > 100 and summary["malformed"] == 0, summary


@needs_fifo
def test_apply_realtime_on_a_thread(monkeypatch):
    """In-process, on a thread of its own: SCHED_FIFO at the priority, and a
    thread that one starts runs at normal priority (SCHED_RESET_ON_FORK)."""
    monkeypatch.setattr(priority, "_single_threaded_blas", lambda: None)  # the test process's BLAS stays
    seen = {}

    def child():
        seen["child"] = os.sched_getscheduler(0)

    def rt():
        seen["result"] = priority.apply_realtime(12, lock_memory=False)
        seen["policy"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority
        t = threading.Thread(target=child)
        t.start()
        t.join()

    t = threading.Thread(target=rt)
    t.start()
    t.join()
    assert seen["result"] == priority.Realtime(priority=12, memory_locked=False)
    assert seen["policy"] & ~RESET_ON_FORK == FIFO and seen["priority"] == 12
    assert seen["child"] == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # this thread untouched


@pytest.mark.parametrize("value, words", [("0", ["--realtime", "1-99"]), ("100", ["--realtime", "1-99"]),
                                          ("fast", ["--realtime", "not a priority"])])
def test_bad_priority_exits_2(tmp_path, capsys, no_run, value, words):
    with pytest.raises(SystemExit) as exc:
        main(_live_args(tmp_path, "--realtime", value))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument --realtime" in err and all(w in err for w in words), err


def test_priority_out_of_range_from_python():
    with pytest.raises(priority.BadInput, match=r"--realtime 0: the priority must be 1-99"):
        priority.apply_realtime(0)


def test_not_permitted_exits_2(tmp_path, capsys, monkeypatch, no_run):
    """No CAP_SYS_NICE, RLIMIT_RTPRIO 0: the system refuses SCHED_FIFO (EPERM,
    simulated: the tests run as root); one line naming the option and why."""
    def refuse(*_a):
        raise PermissionError(errno.EPERM, os.strerror(errno.EPERM))

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(resource, "getrlimit", lambda which: (0, 0))
    assert main(_live_args(tmp_path, "--realtime")) == 2
    err = _one_error_line(capsys, "grabtwin live: error: --realtime 50: cannot run under SCHED_FIFO",
                          os.strerror(errno.EPERM), "RLIMIT_RTPRIO is 0")
    assert "CAP_SYS_NICE" in err


def test_memory_lock_not_permitted_exits_2(tmp_path, capsys, monkeypatch, no_run):
    """SCHED_FIFO granted, mlockall refused (RLIMIT_MEMLOCK too small, no
    CAP_IPC_LOCK; simulated): exit 2 too, never running without it."""
    import ctypes

    class Libc:
        @staticmethod
        def mlockall(flags):
            assert flags == priority.MCL_CURRENT | priority.MCL_FUTURE | priority.MCL_ONFAULT
            ctypes.set_errno(errno.ENOMEM)
            return -1

    monkeypatch.setattr(os, "sched_setscheduler", lambda *_a: None)  # this process stays as it is
    monkeypatch.setattr(priority, "_single_threaded_blas", lambda: None)
    monkeypatch.setattr(priority, "_libc", Libc)
    monkeypatch.setattr(resource, "getrlimit", lambda which: (8 << 20, 8 << 20))
    assert main(_live_args(tmp_path, "--realtime", "60")) == 2
    _one_error_line(capsys, "--realtime: cannot lock the twin's memory (mlockall)", os.strerror(errno.ENOMEM),
                    "8 MiB")


def test_cpu_not_allowed_exits_2(tmp_path, capsys, no_run):
    cpu = max(os.sched_getaffinity(0)) + 1
    assert main(_live_args(tmp_path, "--cpu", str(cpu))) == 2
    _one_error_line(capsys, f"--cpu {cpu}: not one of the cores this process may run on")
