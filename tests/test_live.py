"""``grabtwin live`` beside a machine played by ``grabtwin stream``: real UDP
sockets on loopback, the commands as a user runs them (subprocesses)."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLE_DIR, ready_line, sample
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log, write_log
from grabtwin.live.recorder import read_recording
from grabtwin.live.stream import hostile_datagrams, play_datagrams

DATASHEET = SAMPLE_DIR / "sample-01-slew90-L05.toml"
LOG = SAMPLE_DIR / "sample-01-slew90-L05.csv"
COMMISSION_LOG = SAMPLE_DIR / "sample-03-luff-slew-L08.csv"  # another log of the machine
CLI = [sys.executable, "-m", "grabtwin.cli"]


class Subscriber:
    """Collects the live twin's results on a socket of its own."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.results: list[tuple[float, dict]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.sock.getsockname()[1]}"

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            self.results.append((time.monotonic(), json.loads(data)))

    def wait_for_accepted(self, n: int, timeout_s: float = 60.0) -> None:
        """Until a result reports n samples accepted (the twin has caught up)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.results and self.results[-1][1]["accepted"] >= n:
                return
            time.sleep(0.05)

    def close(self):
        self._stop.set()
        self._thread.join()
        self.sock.close()


def start_live(out: Path, *extra: str, backend: str = "pybullet", publish: str | None = None):
    """Start `grabtwin live`; (process, its port) once it prints that it listens."""
    args = [*CLI, "live", str(DATASHEET), "--listen", "127.0.0.1:0", "--out", str(out), "--backend", backend, *extra]
    if publish:
        args += ["--publish", publish]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = ready_line(proc)  # the contract: one line, flushed, when ready
    assert line.startswith("listening on udp://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
    return proc, int(line.strip().rsplit(":", 1)[1])


def stop_live(proc, sig=signal.SIGTERM, within_s: float = 2.0) -> float:
    """Signal the twin; seconds until it exited (asserted 0)."""
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    took = time.monotonic() - t0
    out, err = proc.communicate()
    if sig != signal.SIGKILL:
        assert rc == 0, err
    return took


def swing_peak(columns, segment):
    from grabtwin.spectra.signals import signal_components

    comps = signal_components(columns, ["grab_tangential"], segment=segment)["grab_tangential"]
    return max(comps, key=lambda c: c.amplitude)


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_live_equals_offline(tmp_path, backend):
    """A sample log streamed into the live twin swings as `grabtwin simulate`
    of the same log: same frequency within 0.2 %, amplitude within 5 %."""
    from grabtwin.spectra.signals import longest_free_segment

    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", "--commission", str(COMMISSION_LOG), backend=backend,
                            publish=sub.address)
    try:
        streamed = subprocess.run([*CLI, "stream", str(LOG), "--to", f"127.0.0.1:{port}", "--speed", "10"],
                                  capture_output=True, text=True, timeout=60)
        assert streamed.returncode == 0, streamed.stderr
        sub.wait_for_accepted(read_log(LOG).n_samples)  # a loaded machine may leave the twin behind
        took = stop_live(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        sub.close()
    assert took < 2.0
    subprocess.run([*CLI, "simulate", str(DATASHEET), str(LOG), "--out", str(tmp_path / "sim.csv"), "--backend",
                    backend], check=True, capture_output=True)
    recorded = read_log(LOG)
    segment = longest_free_segment(recorded.columns)
    rec = read_recording(tmp_path / "rec")
    live = swing_peak(rec.twin.columns, segment)
    offline = swing_peak(read_log(tmp_path / "sim.csv").columns, segment)
    # Measured: 4e-6 and 0.3 % apart (the causal reference's delay).
    assert live.frequency_hz == pytest.approx(offline.frequency_hz, rel=2e-3)
    assert live.amplitude == pytest.approx(offline.amplitude, rel=0.05)
    # Every sample accepted once, recorded once, at the log's times.
    assert rec.summary["accepted"] == recorded.n_samples and rec.summary["malformed"] == 0
    np.testing.assert_array_equal(rec.input.time, recorded.time)
    np.testing.assert_array_equal(rec.twin.time, recorded.time)
    # The results carry the twin's state and the swing frequencies at it,
    # from the first (the maps are built with the twin).
    ok = [r for _, r in sub.results if r["status"] == "ok"]
    assert ok, [r["status"] for _, r in sub.results]
    for key in ("freq_tangential", "freq_radial", "swing_tangential", "swing_radial", "grab_x"):
        assert all(isinstance(r[key], float) and math.isfinite(r[key]) for r in ok), key
    last = ok[-1]
    assert isinstance(last["lateness_p99"], float) and math.isfinite(last["lateness_p99"])
    assert last["freq_tangential"] == pytest.approx(offline.frequency_hz, rel=0.01)
    # The soft sensor runs on the streamed samples: the published estimate is
    # `grabtwin estimate --commission`'s of the same log at the result's time
    # (the same estimator, commissioned on the same log, fed the same samples
    # in the same order).
    from grabtwin.assist.estimate import estimate_log
    from grabtwin.assist.sensor_commissioning import commission_sensor

    ds = load_datasheet(DATASHEET)
    estimate = estimate_log(ds, recorded, commissioning=commission_sensor(ds, [read_log(COMMISSION_LOG)]))
    # In every result from the first: the soft sensor is built with the twin.
    # A result's time is the twin's, up to one 2 ms step past its last sample.
    rows = np.searchsorted(recorded.time, [r["time"] for r in ok], side="right") - 1
    assert rows[0] >= 0
    for key in ("est_swing_tangential", "est_swing_radial"):
        assert all(isinstance(r[key], float) for r in ok), key
        # Measured: equal to the last digit the stream carries.
        np.testing.assert_allclose([r[key] for r in ok], estimate[key][rows], atol=1e-9, rtol=0)
    # And it is the commissioned one: uncommissioned, its pendulum is 1.67 m short.
    bare = estimate_log(ds, recorded)["est_swing_tangential"][rows]
    assert np.max(np.abs(bare - [r["est_swing_tangential"] for r in ok])) > 0.01


def test_hostile_stream(tmp_path):
    """Malformed datagrams, duplicates, reordering, losses and a 2 s silence:
    the twin keeps running, counts each kind exactly, records every valid
    sample once, goes stale in the silence and comes back."""
    ds, log = sample("sample-01-slew90-L05")
    cut = tmp_path / "cut.csv"
    keep = log.time < log.time[0] + 24.0
    write_log(cut, {k: v[keep] for k, v in log.columns.items()})
    speed = 4.0  # a silence of 8 s of machine time is 2 s of wall time
    # The silence 3 s of wall time in: after the start-up (the build, ~0.6 s,
    # and the catch-up on what queued meanwhile), however loaded the machine.
    datagrams, expected = hostile_datagrams(read_log(cut), seed=7, malformed=0.05, duplicate=0.01, reorder=0.01,
                                            lost=0.01, silence_at_s=12.0, silence_s=8.0)
    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", publish=sub.address)
    try:
        play_datagrams(datagrams, ("127.0.0.1", port), speed=speed)
        time.sleep(0.5)
        stop_live(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        sub.close()
    rec = read_recording(tmp_path / "rec")
    counts = {k: rec.summary[k] for k in ("accepted", "malformed", "duplicate", "lost")}
    assert counts == expected.counts()
    assert expected.malformed > 0 and expected.duplicate > 0 and expected.lost > 0
    # Every valid sample once, in order.
    seqs = read_recording(tmp_path / "rec").timing["seq"]
    assert list(seqs) == list(expected.accepted_seqs)
    assert rec.input.n_samples == rec.twin.n_samples == expected.accepted
    # ok before the silence, stale in it, ok after.
    statuses = [r["status"] for _, r in sub.results]
    first_stale = statuses.index("stale")
    assert "ok" in statuses[:first_stale] and "ok" in statuses[first_stale:]
    stale_s = sum(1 for s in statuses if s == "stale") / 10.0  # results at 10 Hz
    assert 1.0 < stale_s < 2.5  # 2 s of silence less the 0.5 s until stale


def test_sigterm_mid_stream_leaves_a_complete_recording(tmp_path):
    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", publish=sub.address)
    streamer = subprocess.Popen([*CLI, "stream", str(LOG), "--to", f"127.0.0.1:{port}", "--speed", "4"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        sub.wait_for_accepted(1)  # the twin built at the first sample (its start-up: ~0.6 s)
        time.sleep(2.0)
        took = stop_live(proc)
    finally:
        streamer.kill()
        streamer.wait()
        if proc.poll() is None:
            proc.kill()
        sub.close()
    assert took < 2.0
    rec = read_recording(tmp_path / "rec")
    assert rec.summary["accepted"] == rec.input.n_samples == rec.twin.n_samples > 100
    assert read_log(tmp_path / "rec" / "input.parquet").n_samples == rec.summary["accepted"]


def test_kill_9_loses_at_most_the_last_second(tmp_path):
    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", "--publish-rate", "20", publish=sub.address)
    streamer = subprocess.Popen([*CLI, "stream", str(LOG), "--to", f"127.0.0.1:{port}", "--speed", "4"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        sub.wait_for_accepted(1)  # the twin built at the first sample (its start-up: ~0.6 s)
        time.sleep(3.0)
        killed_at = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        streamer.kill()
        streamer.wait()
        sub.close()
    # What the twin had accepted 1.2 s before it died is on disk.
    before = [r["accepted"] for t, r in sub.results if t < killed_at - 1.2]
    assert before and before[-1] > 100
    log = read_log(tmp_path / "rec" / "input.parquet")
    assert log.n_samples >= before[-1]
    assert read_log(tmp_path / "rec" / "twin.parquet").n_samples >= before[-1]


def test_starting_before_the_first_sample_and_port_zero(tmp_path):
    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", "--duration", "0.6", publish=sub.address)
    try:
        assert port > 0
        rc = proc.wait(timeout=10)
        assert rc == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        sub.close()
    assert sub.results and all(r["status"] == "starting" and r["time"] is None for _, r in sub.results)
    assert json.loads((tmp_path / "rec" / "summary.json").read_text())["accepted"] == 0


def test_lateness_percentiles_within_their_bin():
    from grabtwin.live.runtime import _Lateness

    rng = np.random.default_rng(3)
    values = rng.lognormal(mean=math.log(4e-4), sigma=0.8, size=20000)
    lat = _Lateness()
    for k, v in enumerate(values):
        lat.add(k * 1e-3, float(v))
    s = lat.summary()
    assert s["max"] == values.max()
    for q in (50, 99):
        # Log bins of 1.16 % width: the geometric middle is within 0.6 %.
        assert s[f"p{q}"] == pytest.approx(np.percentile(values, q), rel=0.008)


def test_startup_is_reported_apart_from_the_running_twin(tmp_path):
    """The twin, its frequency maps and soft sensor are built at the first
    sample (~0.6 s), in the way of the samples streamed meanwhile (here x4,
    400 a second). Those, and the ones queued behind them, are the start-up
    until the twin has caught up with the stream; their lateness is in the
    startup_* figures only, the running lateness and overruns are the rest's
    (recomputed from timing.parquet)."""
    from grabtwin.live.runtime import CATCH_UP_MAX_S

    ds, log = sample("sample-01-slew90-L05")
    cut = tmp_path / "cut.csv"
    keep = log.time < log.time[0] + 32.0  # 8 s of wall time
    write_log(cut, {k: v[keep] for k, v in log.columns.items()})
    n = int(keep.sum())
    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", publish=sub.address)
    try:
        subprocess.run([*CLI, "stream", str(cut), "--to", f"127.0.0.1:{port}", "--speed", "4"], check=True,
                       capture_output=True, timeout=60)
        sub.wait_for_accepted(n)  # a loaded machine may leave the twin behind
        stop_live(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        sub.close()
    rec = read_recording(tmp_path / "rec")
    s, timing = rec.summary, rec.timing
    assert s["accepted"] == n and s["lost"] == 0 and s["unprocessed"] == 0, s
    np.testing.assert_array_equal(timing["seq"], np.arange(n))
    arrival, done, late = timing["arrival_s"], timing["done_s"], timing["lateness_s"]
    k = s["startup_samples"]
    # All that were taken while the first was being built (the loop takes
    # what waits between the build's parts) are start-up ones...
    waited = int(np.sum(arrival < done[0]))
    assert 10 < waited <= k < n, (waited, k)
    # Its wall time is from the build's start (after the first arrived,
    # before it was done) to the last one done.
    assert done[k - 1] - done[0] < s["startup_s"] <= done[k - 1] - arrival[0]
    assert s["startup_lateness_max_s"] == late[:k].max()
    rest = late[k:]
    if done[k - 1] - done[0] < CATCH_UP_MAX_S:
        # ...up to the first the twin was done with before the next arrived
        # (it was not there yet when the twin looked, right after the step).
        assert k < n // 2 and arrival[k] > done[k - 1], (k, arrival[k], done[k - 1])
        assert s["lateness_max_s"] == rest.max() < s["startup_lateness_max_s"]
    else:
        # ...or, on a machine too loaded to step 400 samples a second, up to
        # the one that crossed the cap: the twin still behind is not starting
        # but falling behind, and the running figures must show it.
        assert done[k - 2] - done[0] < CATCH_UP_MAX_S <= done[k - 1] - done[0]
        assert s["lateness_max_s"] == rest.max()
    # The running figures are the rest's, exactly (the percentiles to their
    # bin: 1.16 % wide, its geometric middle within 0.6 % of any in it).
    for q in (50, 99):
        exact = np.sort(rest)[math.ceil(q / 100.0 * len(rest)) - 1]  # the order statistic the histogram bins
        assert s[f"lateness_p{q}_s"] == pytest.approx(exact, rel=0.006)
    interval = np.diff(timing["time"][k:])
    assert s["overruns"] == int(np.sum(rest[:-1] > interval))


def test_a_twin_that_falls_behind_catches_up_without_dropping(tmp_path):
    """Streamed 40x faster than real time the twin cannot keep up (each
    sample costs it more than the 0.25 ms the stream leaves): samples wait in
    the socket and are all taken, late, in order."""
    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", publish=sub.address)
    n = read_log(LOG).n_samples
    try:
        subprocess.run([*CLI, "stream", str(LOG), "--to", f"127.0.0.1:{port}", "--speed", "40"], check=True,
                       capture_output=True, timeout=60)
        sub.wait_for_accepted(n)
        stop_live(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        sub.close()
    rec = read_recording(tmp_path / "rec")
    assert rec.summary["accepted"] == n and rec.summary["lost"] == 0 and rec.summary["duplicate"] == 0, rec.summary
    assert rec.summary["overflowed"] == 0 and rec.summary["unprocessed"] == 0
    assert rec.summary["overruns"] > 0  # it did fall behind
    assert rec.summary["lateness_max_s"] > 0.1
    np.testing.assert_array_equal(rec.timing["seq"], np.arange(n))
    # Never caught up: its start-up ended CATCH_UP_MAX_S after the first
    # sample was done, and the samples after it count as the running twin's
    # (the lateness and overruns above).
    from grabtwin.live.runtime import CATCH_UP_MAX_S

    k = rec.summary["startup_samples"]
    done = rec.timing["done_s"]
    assert 1 < k < n
    assert done[k - 2] - done[0] < CATCH_UP_MAX_S <= done[k - 1] - done[0]


def test_the_lateness_window_stays_bounded_without_a_subscriber():
    # It used to be trimmed only when a result was published: a twin with
    # no --publish kept every sample's lateness (36 MB an hour at 100 Hz).
    from grabtwin.live.runtime import LATENESS_WINDOW_S, _Lateness

    lat = _Lateness()
    for k in range(50_000):
        lat.add(k * 1e-3, 1e-3)  # 50 s of a 1 kHz stream
    assert len(lat._recent) <= LATENESS_WINDOW_S / 1e-3 + 1


def test_live_runs_the_damping_controller_on_the_stream(tmp_path):
    """``grabtwin live --damping FILE``: the controller runs on the streamed
    samples, as on the machine, and each result's ``valve_slew_command`` is
    the command the same controller gives offline, fed the recording's
    samples in order, at the result's sample."""
    from grabtwin.assist.damping import DampingController

    gains = Path(__file__).parent / "fixtures" / "damping-sample.toml"
    sub = Subscriber()
    proc, port = start_live(tmp_path / "rec", "--damping", str(gains), publish=sub.address)
    try:
        streamed = subprocess.run([*CLI, "stream", str(LOG), "--to", f"127.0.0.1:{port}", "--speed", "10"],
                                  capture_output=True, text=True, timeout=60)
        assert streamed.returncode == 0, streamed.stderr
        recorded = read_log(LOG)
        sub.wait_for_accepted(recorded.n_samples)
        stop_live(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        sub.close()
    ok = [r for _, r in sub.results if r["status"] == "ok"]
    assert ok and all(isinstance(r["valve_slew_command"], float) for r in ok)
    controller = DampingController.from_file(gains)
    names = [n for n in recorded.columns if n != "time" and not n.startswith("grab_")]
    offline = np.array([controller.step(t, {n: float(recorded[n][k]) for n in names})["valve_slew"]
                        for k, t in enumerate(recorded.time.tolist())])
    rows = np.searchsorted(recorded.time, [r["time"] for r in ok], side="right") - 1
    # Measured: equal to the last digit the stream carries.
    np.testing.assert_allclose([r["valve_slew_command"] for r in ok], offline[rows], atol=1e-9, rtol=0)
    # It does act: during the slew the command is not the operator's.
    assert np.max(np.abs(offline - recorded["valve_slew"])) > 0.02
