"""`grabtwin stream`: a log played over UDP (loopback only) as the machine
would send it, received by StreamGate; hostile streams played the same way."""

from __future__ import annotations

import argparse
import json
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from grabtwin.io.machine_log import LOG_COLUMNS, read_log, write_log
from grabtwin.live.protocol import RECV_BUFFER_BYTES, StreamGate
from grabtwin.live.stream import (
    BadAddress,
    hostile_datagrams,
    main,
    play_datagrams,
    register,
    resolve_address,
    stream_log,
)

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.csv"
SPEED = 20.0


def counts(accepted: int = 0, malformed: int = 0, duplicate: int = 0, lost: int = 0) -> dict[str, int]:
    return {"accepted": accepted, "malformed": malformed, "duplicate": duplicate, "lost": lost}


@pytest.fixture(scope="module")
def short_log_path(tmp_path_factory) -> Path:
    """The first 3 s of a bundled sample (300 samples), in SI, as CSV."""
    full = read_log(SAMPLE)
    keep = full.time < full.time[0] + 3.0
    path = tmp_path_factory.mktemp("log") / "short.csv"
    write_log(path, {name: full[name][keep] for name in full.columns})
    return path


@pytest.fixture(scope="module")
def short_log(short_log_path):
    return read_log(short_log_path)


class Receiver:
    """A UDP socket on 127.0.0.1 (port 0) feeding a StreamGate on a thread."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.address = f"127.0.0.1:{self.port}"
        self.gate = StreamGate()
        self.samples = []
        self.datagrams = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(RECV_BUFFER_BYTES)
            except socket.timeout:
                continue
            self.datagrams += 1
            sample = self.gate.offer(data)
            if sample is not None:
                self.samples.append(sample)

    def wait_for(self, datagrams: int, timeout_s: float = 5.0):
        deadline = time.monotonic() + timeout_s
        while self.datagrams < datagrams and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.05)  # nothing more should come
        return self

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()


@pytest.fixture
def receiver():
    r = Receiver()
    yield r
    r.close()


def log_columns(log):
    return [c for c in LOG_COLUMNS if log.has(c)]


def assert_samples_are_the_log(samples, log, *, first_seq=0, time_offset=0.0, backwards=False):
    """Sample k carries row k of the log (row n-1-k backwards, rates negated) at the log's time k."""
    names = log_columns(log)
    rates = {"slew_rate", "luff_rate", "cable_rate"}
    assert [s.seq for s in samples] == list(range(first_seq, first_seq + log.n_samples))
    for k, s in enumerate(samples):
        assert set(s.values) == set(names)
        assert s.time == log.time[k] + time_offset
        for name in names:
            if name == "time":
                continue
            expected = float(log[name][log.n_samples - 1 - k if backwards else k])
            if backwards and name in rates:
                expected = -expected
            assert s.values[name] == expected or (math.isnan(expected) and math.isnan(s.values[name])), name


def test_a_log_arrives_whole_exact_and_paced(short_log, receiver):
    sends = []
    report = stream_log(short_log, receiver.address, speed=SPEED, on_sent=lambda *a: sends.append(a))
    receiver.wait_for(short_log.n_samples)
    n = short_log.n_samples
    assert report.sent == n and report.passes == 1 and not report.stopped
    assert receiver.gate.counts() == counts(accepted=n)
    assert_samples_are_the_log(receiver.samples, short_log)
    # Pacing: each send at start + (t_k - t_0)/speed, never early, never far late.
    scheduled = np.array([a[0] for a in sends])
    sent = np.array([a[1] for a in sends])
    np.testing.assert_allclose(scheduled, (short_log.time - short_log.time[0]) / SPEED, rtol=0, atol=1e-12)
    assert (sent >= scheduled).all()
    assert (sent - scheduled).max() < 0.1 and report.max_behind_s < 0.1
    duration = (short_log.time[-1] - short_log.time[0]) / SPEED
    assert duration <= report.wall_s < duration + 0.25


def test_loop_continues_seq_and_time(short_log, receiver):
    n = short_log.n_samples
    stop = threading.Event()

    def on_sent(scheduled, sent, payload):
        if json.loads(payload)["seq"] == 2 * n + 9:
            stop.set()

    report = stream_log(short_log, ("127.0.0.1", receiver.port), speed=200.0, loop=True, stop_event=stop,
                        on_sent=on_sent)
    receiver.wait_for(2 * n + 10)
    assert report.stopped and report.sent == 2 * n + 10 and report.passes == 2
    assert receiver.gate.counts() == counts(accepted=2 * n + 10)
    period = short_log.time[-1] - short_log.time[0] + short_log.sample_period_s
    samples = receiver.samples
    assert_samples_are_the_log(samples[:n], short_log)
    # The second pass plays the log backwards: the machine returns, it never jumps.
    assert_samples_are_the_log(samples[n:2 * n], short_log, first_seq=n, time_offset=period, backwards=True)
    assert [s.time for s in samples[2 * n:]] == [t + 2 * period for t in short_log.time[:10]]
    assert all(b.time - a.time > 0 for a, b in zip(samples, samples[1:]))


def test_a_late_sender_sends_at_once_without_skipping(short_log, receiver):
    sends = []

    def slow(scheduled, sent, payload):
        sends.append((scheduled, sent))
        if len(sends) == 5:
            time.sleep(0.2)  # falls ~0.2 s behind

    report = stream_log(short_log, receiver.address, speed=SPEED, on_sent=slow)
    receiver.wait_for(short_log.n_samples)
    assert receiver.gate.counts() == counts(accepted=short_log.n_samples)
    assert report.max_behind_s >= 0.19
    # Behind: the next sends go back to back until the schedule catches up.
    assert sends[5][1] - sends[4][1] >= 0.19 and sends[6][1] - sends[5][1] < 0.05


def test_hostile_stream_over_loopback(short_log, receiver):
    datagrams, expected = hostile_datagrams(short_log, seed=11, malformed=0.1, duplicate=0.05, reorder=0.05,
                                            lost=0.05, silence_at_s=1.0, silence_s=0.5)
    report = play_datagrams(datagrams, receiver.address, speed=SPEED)
    receiver.wait_for(len(datagrams))
    assert report.sent == len(datagrams) and receiver.datagrams == len(datagrams)
    assert receiver.gate.counts() == expected.counts()
    assert tuple(s.seq for s in receiver.samples) == expected.accepted_seqs


# --- the command ----------------------------------------------------------------

def run_cli(*args, timeout=20) -> subprocess.CompletedProcess:
    code = "import sys; from grabtwin.live.stream import main; sys.exit(main())"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_cli_streams_a_log(short_log_path, short_log, receiver):
    done = run_cli(str(short_log_path), "--to", receiver.address, "--speed", "40")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"done: sent {short_log.n_samples} samples")
    receiver.wait_for(short_log.n_samples)
    assert receiver.gate.counts() == counts(accepted=short_log.n_samples)
    assert_samples_are_the_log(receiver.samples, short_log)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cli_loop_stops_cleanly_on_a_signal(short_log_path, receiver, sig):
    code = "import sys; from grabtwin.live.stream import main; sys.exit(main())"
    child = subprocess.Popen([sys.executable, "-c", code, str(short_log_path), "--to", receiver.address,
                              "--speed", "10", "--loop"], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        receiver.wait_for(20, timeout_s=10)
        assert receiver.datagrams >= 20
        child.send_signal(sig)
        out, err = child.communicate(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=10)
    assert child.returncode == 0, err
    assert out.startswith("stopped: sent ") and err == ""
    assert receiver.gate.counts()["accepted"] == receiver.datagrams and receiver.gate.counts()["malformed"] == 0


@pytest.mark.parametrize("to,problem", [
    ("127.0.0.1", "not HOST:PORT"),
    (":9000", "not HOST:PORT"),
    ("127.0.0.1:http", "port 'http' is not an integer"),
    ("127.0.0.1:0", "port 0 is no destination"),
    ("127.0.0.1:70000", "port 70000 outside"),
    ("[::1:9000", "not HOST:PORT"),
    ("::1:9000", "IPv6 host goes in brackets"),
])
def test_cli_bad_address_is_one_line_exit_2(short_log_path, capsys, to, problem):
    assert main([str(short_log_path), "--to", to]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"grabtwin stream: error: --to {to!r}: ") and problem in err


def test_cli_bad_log_is_one_line_exit_2(tmp_path, capsys, receiver):
    assert main([str(tmp_path / "missing.csv"), "--to", receiver.address]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path / "missing.csv") in err
    bad = tmp_path / "bad.csv"
    bad.write_text("time,slew_angle,luff_angle\n0,0,1\n0.01,0,1\n")
    assert main([str(bad), "--to", receiver.address]) == 2
    err = capsys.readouterr().err
    assert err == f"grabtwin stream: error: {bad}: column 'cable_length': missing required column\n"
    assert receiver.datagrams == 0


def test_register_adds_the_command_to_a_parser(short_log_path):
    parser = argparse.ArgumentParser(prog="grabtwin")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["stream", str(short_log_path), "--to", "127.0.0.1:9", "--speed", "2.5", "--loop"])
    assert (args.log, args.to, args.speed, args.loop) == (str(short_log_path), "127.0.0.1:9", 2.5, True)
    assert callable(args.func)
    with pytest.raises(SystemExit):
        parser.parse_args(["stream", str(short_log_path), "--to", "127.0.0.1:9", "--speed", "0"])


def test_resolve_address_accepts_ipv4_and_bracketed_ipv6():
    family, sockaddr = resolve_address("127.0.0.1:5005")
    assert family == socket.AF_INET and sockaddr == ("127.0.0.1", 5005)
    with pytest.raises(BadAddress):
        resolve_address("127.0.0.1:-1")


def test_a_signal_that_lands_while_the_stop_event_is_locked_still_stops():
    """The commands' SIGINT/SIGTERM handler (grabtwin.cli_args.stop_on_signals)
    runs in the main thread between two bytecodes, possibly while that thread
    holds the stop event's lock inside ``stop.wait()``: setting the event
    there took the lock again and hung (``grabtwin stream --loop``, once in
    CI). Here the signal lands with the lock held on purpose (the event's
    condition, a CPython detail); the event is set once it is released."""
    import os

    from grabtwin.cli_args import stop_on_signals

    with stop_on_signals(threading.Event()) as stop:
        with stop._cond:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler has run: a plain stop.set() would never have returned
            assert not stop.is_set()
        assert stop.wait(5.0)
