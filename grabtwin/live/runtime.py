"""The twin beside the working machine (spec/live-stream.md).

One thread does everything in order: receive a datagram, judge it by the
stream's rules (grabtwin.live.protocol), push an accepted sample to the
causal reference and advance the stepping core to its machine time
(grabtwin.twin.core), hand the rows to the recorder (grabtwin.live.recorder,
which writes in its own thread) and, at the publish rate, send a result.
Nothing is dropped to catch up: datagrams wait in the socket's buffer (made
large) and are taken in order, so a twin that falls behind shows it as
lateness and catches up when the machine gives it time.

Lateness is measured from the datagram's arrival at the socket (the kernel's
receive timestamp, SO_TIMESTAMPNS, where the platform has it; the moment it
was read otherwise) to the moment the twin has simulated up to its machine
time. A sample whose lateness exceeds the machine-time interval to the next
accepted sample is an overrun.

The twin is built at the first accepted sample, its frequency maps and soft
sensor with it, in this thread too: built in a thread beside the stepping,
the maps held the GIL against it (the first running samples fell up to
~15 ms behind) and the soft sensor then caught up on the samples that had
waited for it in one go (one sample ~11 ms late), transients that landed at
random in the running lateness percentiles. Built in the way, their cost is
paid once, at a known moment, and reported apart: the start-up lasts until
the twin has caught up with the stream (run_live says exactly when).
"""

from __future__ import annotations

import collections
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grabtwin.assist.estimator import SwingEstimate, SwingEstimator, sensor_map
from grabtwin.io.datasheet import Datasheet
from grabtwin.live.protocol import RECV_BUFFER_BYTES, Sample, StreamGate, encode_result
from grabtwin.live.recorder import Recorder
from grabtwin.twin.core import Frames, SteppingCore
from grabtwin.twin.machine import Twin
from grabtwin.twin.references import CausalReference
from grabtwin.twin.replay import ReplayOptions, open_drives
from grabtwin.twin.simulated_log import simulated_columns, swing_components
from grabtwin.twin.swing_modes import SwingFrequencyMap

SOCKET_BUFFER_BYTES = 8 << 20  # where granted: 6553 sample datagrams (measured, loopback), 6.5 s at 1 kHz
LATENESS_WINDOW_S = 10.0  # lateness_p99 in the results: over this much wall time
MAX_WAIT_S = 0.05  # the longest the loop blocks: the bound on reacting to a stop
PRESSURE_SAMPLE_COLUMNS = ("p_slew_a", "p_slew_b", "p_luff_piston", "p_luff_rod")
# The longest catch-up after the first sample is done (at 100 Hz the twin
# catches up in about 0.1 s): a twin still behind the stream after this is not
# starting but falling behind, which its running lateness and overruns must
# show, not the start-up figures hide.
CATCH_UP_MAX_S = 2.0


@dataclass(frozen=True)
class LiveOptions:
    listen: tuple[str, int]
    out_dir: Path
    publish: tuple[str, int] | None = None
    publish_rate_hz: float = 10.0
    stale_after_s: float = 0.5
    duration_s: float | None = None
    twin: ReplayOptions = field(default_factory=ReplayOptions)
    # A damping file (grabtwin tune's DIR/damping.toml): the swing damping
    # controller runs on the streamed samples, as it would on the machine, and
    # its slew valve command is published as valve_slew_command.
    damping: Path | None = None
    # Commissioning logs of this machine: the soft sensor (and the damping
    # controller's) takes its swing length from them
    # (grabtwin.assist.sensor_commissioning).
    commission: tuple[Path, ...] = ()


class _Clock:
    """Wall time as seconds since the runtime started, on one clock for
    the kernel's timestamps and ours (CLOCK_REALTIME, which SO_TIMESTAMPNS
    uses)."""

    def __init__(self):
        self.start_ns = time.time_ns()

    def now(self) -> float:
        return (time.time_ns() - self.start_ns) * 1e-9

    def of_ns(self, ns: int) -> float:
        return (ns - self.start_ns) * 1e-9


class _Receiver:
    """The UDP socket and a queue in front of it, with the arrival time of
    each datagram (the kernel's receive timestamp where Python exposes
    SO_TIMESTAMPNS, the moment it is read otherwise).

    The kernel's buffer alone holds a few thousand datagrams (8 MB where the
    system allows it); a twin that falls behind a fast stream for longer
    would lose samples there. So every call first takes all that waits on
    the socket into the queue (non-blocking, a few us each), then hands out
    the oldest: the loop comes back every sample, and samples wait in the
    queue instead, up to MAX_BACKLOG of them (about 100 s of a 1 kHz
    stream). One thread: a reader thread of its own would contend for the
    GIL with the stepping at every datagram."""

    MAX_BACKLOG = 100_000

    def __init__(self, address: tuple[str, int], clock: _Clock):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER_BYTES)
            self._stamped = hasattr(socket, "SO_TIMESTAMPNS")
            if self._stamped:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_TIMESTAMPNS, 1)
            self.sock.bind(address)
        except OSError as exc:
            self.sock.close()
            raise ValueError(f"--listen {address[0]}:{address[1]}: cannot listen there: {exc.strerror or exc}") \
                from None
        except BaseException:
            self.sock.close()
            raise
        self._clock = clock
        self._anc = socket.CMSG_SPACE(16)
        self._queue: collections.deque[tuple[bytes, float]] = collections.deque()
        self.overflowed = 0  # datagrams dropped because the backlog was full

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]

    def _read(self) -> tuple[bytes, float] | None:
        """One datagram from the socket, None if none came within its timeout."""
        try:
            if not self._stamped:
                data = self.sock.recv(RECV_BUFFER_BYTES)
                return data, self._clock.now()
            data, anc, _flags, _addr = self.sock.recvmsg(RECV_BUFFER_BYTES, self._anc)
        except (TimeoutError, BlockingIOError):
            return None
        for level, kind, payload in anc:
            if level == socket.SOL_SOCKET and kind == socket.SO_TIMESTAMPNS and len(payload) >= 16:
                sec, nsec = struct.unpack("qq", payload[:16])
                return data, self._clock.of_ns(sec * 1_000_000_000 + nsec)
        return data, self._clock.now()

    def _keep(self, got: tuple[bytes, float]) -> None:
        if len(self._queue) >= self.MAX_BACKLOG:
            self.overflowed += 1
        else:
            self._queue.append(got)

    def take_waiting(self) -> int:
        """Take all that waits on the socket into the queue; the backlog then
        (0: nothing waits anywhere, the twin has caught up with the stream)."""
        self.sock.setblocking(False)
        while (got := self._read()) is not None:
            self._keep(got)
        return len(self._queue)

    def receive(self, timeout_s: float) -> tuple[bytes, float] | None:
        """The oldest datagram not yet taken and its arrival time, or None
        when none came within timeout_s."""
        if not self.take_waiting():
            self.sock.settimeout(max(timeout_s, 0.0))
            got = self._read()
            if got is None:
                return None
            self._keep(got)
        return self._queue.popleft() if self._queue else None

    @property
    def backlog(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        self.sock.close()


class _Lateness:
    """Lateness of the accepted samples: all of them in a histogram (the
    twin runs for days, so memory must not grow with them), the last window
    of wall time exactly."""

    # Log-spaced bins from 1 us to 100 s: a percentile is good to 1.2 %
    # (the bin's width), the maximum is exact.
    EDGES = np.geomspace(1e-6, 100.0, 1601)

    def __init__(self):
        self._counts = np.zeros(len(self.EDGES) + 1, dtype=np.int64)
        self.max = -math.inf
        self._recent: collections.deque[tuple[float, float]] = collections.deque()

    def add(self, done_s: float, lateness_s: float) -> None:
        self._counts[int(np.searchsorted(self.EDGES, lateness_s))] += 1
        self.max = max(self.max, lateness_s)
        self._recent.append((done_s, lateness_s))
        self._forget(done_s)

    def _forget(self, now_s: float) -> None:
        """Drop what is older than the window (here, not only when a result
        is published: a twin without a subscriber must not grow)."""
        recent = self._recent
        while recent and recent[0][0] < now_s - LATENESS_WINDOW_S:
            recent.popleft()

    def percentile(self, q: float) -> float:
        """The q-th percentile of all lateness so far (the geometric middle
        of its bin), NaN before the first sample."""
        total = int(self._counts.sum())
        if total == 0:
            return math.nan
        i = int(np.searchsorted(np.cumsum(self._counts), math.ceil(q / 100.0 * total)))
        if i == 0:
            return float(self.EDGES[0])
        if i >= len(self.EDGES):
            return self.max
        return float(math.sqrt(self.EDGES[i - 1] * self.EDGES[i]))

    def summary(self) -> dict[str, float]:
        if self.max == -math.inf:
            return {"p50": math.nan, "p99": math.nan, "max": math.nan}
        return {"p50": self.percentile(50), "p99": self.percentile(99), "max": self.max}

    def recent_p99(self, now_s: float) -> float:
        self._forget(now_s)
        if not self._recent:
            return math.nan
        return float(np.percentile([x for _, x in self._recent], 99))


class _TwinRows:
    """An observer of the core: every row it records as a row of the
    simulated log, with the swing, to the recorder; the latest kept for
    the published results."""

    def __init__(self, ds: Datasheet, core: SteppingCore, recorder: Recorder):
        self._ds, self._model, self._recorder = ds, core.twin.model, recorder
        self._hydraulic = {"slew_hydraulic": core.slew.hydraulic, "luff_hydraulic": core.luff.hydraulic}
        self.latest: dict[str, float] = {}

    def __call__(self, frames: Frames) -> None:
        cols = simulated_columns(self._ds, frames.columns, **self._hydraulic)
        cols["swing_tangential"], cols["swing_radial"] = swing_components(
            self._model, cols["slew_angle"], cols["luff_angle"], cols["grab_x"], cols["grab_y"])
        names = list(cols)
        for k, t in enumerate(frames.time.tolist()):
            row = {"time": t, **{name: float(cols[name][k]) for name in names}}
            self._recorder.append("twin", row)
            self.latest = row


class _LiveTwin:
    """The twin, its core, its references, its frequency maps and the soft
    sensor, all built at the first sample before it is stepped (see the
    module's docstring for why not beside the stepping)."""

    def __init__(self, ds: Datasheet, options: ReplayOptions, first: Sample, recorder: Recorder,
                 between=lambda: None, damping=None, commissioning=None):
        """``between()`` is called between the parts of the build: the loop
        does not take datagrams meanwhile, and the kernel's buffer holds only
        a few thousand (the receiver's queue holds many more)."""
        v = first.values
        self.reference = CausalReference(t0=first.time, dt=options.timestep_s, cutoff_hz=options.tracking_bandwidth_hz)
        self.reference.push(first.time, v["slew_angle"], v["luff_angle"], v["cable_length"],
                            slew_rate=v.get("slew_rate", math.nan), luff_rate=v.get("luff_rate", math.nan))
        self.twin = Twin(ds, v["cable_length"], backend=options.backend, timestep_s=options.timestep_s,
                         options=options.model)
        try:
            between()
            slew0, slew_rate0, luff0, luff_rate0 = self.reference.start()
            self.twin.place(slew0, luff0, slew_rate=slew_rate0, luff_rate=luff_rate0)
            pressures = {c: v[c] for c in PRESSURE_SAMPLE_COLUMNS if math.isfinite(v.get(c, math.nan))}
            slew, luff = open_drives(ds, self.twin.model, options, luff0, first.time, pressures=pressures)
            self.core = SteppingCore(self.twin, slew, luff, self.reference, t0=first.time)
            self.rows = _TwinRows(ds, self.core, recorder)
            self.core.observers.append(self.rows)
            # The maps (~0.2-0.3 s each) are built here, in the way of the
            # first samples, not beside them: a thread of their own held the
            # GIL against the stepping. So the first result already carries
            # the frequencies, and the soft sensor (grabtwin.assist.estimator,
            # the swing read from the streamed pressures) sees every sample as
            # it is stepped, in the stream's order, as `grabtwin estimate` does.
            model = self.twin.model
            between()
            self.frequencies = SwingFrequencyMap.for_twin(ds, model, luff0, options)
            between()
            locked = sensor_map(ds, model)
            between()
            self.estimator = SwingEstimator(ds, locked, commissioning=commissioning)
            self.estimate: SwingEstimate | None = None
            # The damping controller reads the machine's samples, not the
            # twin's: it is what would run on the machine, beside the twin.
            self.damping = damping
            self.command: float | None = None
        except BaseException:
            self.twin.close()
            raise
        self._first = first
        self.last_values = first.values  # the last accepted sample's (its recorded pressures, for the results)

    def advance(self, sample: Sample) -> Frames:
        """Simulate up to this accepted sample (the first one started the
        reference), then estimate the swing from it."""
        self.last_values = sample.values
        if sample is not self._first:
            v = sample.values
            self.reference.push(sample.time, v["slew_angle"], v["luff_angle"], v["cable_length"])
        frames = self.core.advance((sample.time,))
        self.estimate = self.estimator.step(sample.time, sample.values)
        if self.damping is not None:
            operator = sample.values.get("valve_slew", math.nan)
            # Without the operator's command (an optional column) there is
            # nothing to add the damping to: no command, the controller not stepped.
            self.command = (self.damping.step(sample.time, sample.values)["valve_slew"]
                            if math.isfinite(operator) else None)
        return frames

    def close(self) -> None:
        try:
            self.core.close()
        finally:
            self.twin.close()


@dataclass
class LiveSummary:
    counters: dict[str, int]
    overruns: int
    lateness_s: dict[str, float]
    real_time_factor: float
    simulated_s: float
    wall_s: float
    stale_periods: int
    backend: str
    hydraulics: str
    # Datagrams received but never taken: dropped while the backlog was full,
    # and still waiting when the twin was stopped.
    overflowed: int = 0
    unprocessed: int = 0
    # The start-up: from the start of building the twin at the first sample
    # to the twin having caught up with the stream, and the samples taken in
    # it (the first included), apart from the running lateness and overruns.
    startup_s: float = math.nan
    startup_samples: int = 0
    startup_lateness_max_s: float = math.nan

    def as_dict(self) -> dict:
        return {
            **self.counters, "overruns": self.overruns,
            "lateness_p50_s": self.lateness_s["p50"], "lateness_p99_s": self.lateness_s["p99"],
            "lateness_max_s": self.lateness_s["max"], "real_time_factor": self.real_time_factor,
            "simulated_s": self.simulated_s, "wall_s": self.wall_s, "stale_periods": self.stale_periods,
            "backend": self.backend, "hydraulics": self.hydraulics,
            "overflowed": self.overflowed, "unprocessed": self.unprocessed,
            "startup_s": self.startup_s, "startup_samples": self.startup_samples,
            "startup_lateness_max_s": self.startup_lateness_max_s,
        }


def _prepare(options: ReplayOptions) -> None:
    """The one-off costs paid before listening, not at the first sample:
    the engine's module, the compiled loop (built or loaded from the cache)
    and, on PyBullet, the lookup of its C client API."""
    from grabtwin.twin import kernel

    if options.backend == "pybullet":
        import grabtwin.backends.pybullet.backend  # noqa: F401
        if kernel.compiled_library() is not None:
            kernel._bullet_api()
    else:
        import grabtwin.backends.mujoco.backend  # noqa: F401
        kernel.compiled_library()


def run_live(ds: Datasheet, options: LiveOptions, *, stop: threading.Event | None = None,
             ready=None) -> LiveSummary:
    """Run until ``stop`` is set or ``duration_s`` of wall time has passed;
    ``ready(address)`` is called once the socket listens.

    The twin is built at the first accepted sample (its cable length is the
    model's), then works off the samples that queued meanwhile. Its start-up
    lasts from the start of the build to the first accepted sample after
    which no datagram waits, in the socket or the receiver's queue, once it
    is stepped (the twin has caught up with the stream), or at the latest
    CATCH_UP_MAX_S after the first sample was done. The start-up samples,
    that last one included, are recorded (timing.parquet) like the others
    but summed up in the summary's ``startup_*`` figures (``startup_s`` its
    wall time), apart from the running twin's lateness percentiles and
    overruns: they measure the build, once, not the twin keeping up."""
    stop = stop or threading.Event()
    _prepare(options.twin)
    commissioning = None
    if options.commission:  # a bad log fails here, before anything listens
        from grabtwin.assist.sensor_commissioning import commission_sensor
        from grabtwin.io.machine_log import read_log

        commissioning = commission_sensor(ds, [read_log(path) for path in options.commission])
    damping = None
    if options.damping is not None:  # a bad file fails here, before anything listens
        from grabtwin.assist.damping import DampingController

        damping = DampingController.from_file(options.damping, commissioning=commissioning)
    clock = _Clock()
    recorder = Recorder(options.out_dir)  # first: it refuses a directory that holds a recording
    try:
        receiver = _Receiver(options.listen, clock)
    except BaseException:
        recorder.close()
        raise
    publisher = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if options.publish else None
    gate = StreamGate()
    lateness = _Lateness()
    live: _LiveTwin | None = None
    stepping_s = 0.0
    overruns = 0
    starting = True  # until the twin has caught up with the stream after its build
    build_start = built = math.nan
    startup_s = math.nan
    startup_samples = 0
    startup_max = 0.0
    stale_periods = 0
    stale = False
    previous: tuple[float, float] | None = None  # (machine time, lateness) of the last accepted sample
    last_accept_wall = -math.inf
    result_seq = 0
    period = 1.0 / options.publish_rate_hz
    started = clock.now()
    next_publish = started
    deadline = math.inf if options.duration_s is None else started + options.duration_s
    try:
        if ready is not None:
            ready(receiver.address)
        while not stop.is_set():
            now = clock.now()
            if now >= deadline:
                break
            wait = min(MAX_WAIT_S, next_publish - now, deadline - now)
            got = receiver.receive(wait)
            if got is not None:
                data, arrival = got
                sample = gate.offer(data)
                if sample is not None:
                    if live is None:
                        build_start = clock.now()
                        live = _LiveTwin(ds, options.twin, sample, recorder, between=receiver.take_waiting,
                                         damping=damping, commissioning=commissioning)
                    # After the build: the real-time factor is the stepping's, not the start-up's.
                    t_start = clock.now()
                    live.advance(sample)  # its observer records the simulated rows
                    done = clock.now()
                    stepping_s += done - t_start
                    late = done - arrival
                    if starting:
                        if startup_samples == 0:
                            built = done  # its step is the build's too: the soft sensor opens its model at it
                        startup_samples += 1
                        startup_max = max(startup_max, late)
                        # Caught up: what comes next is the running twin's.
                        if done - built >= CATCH_UP_MAX_S or receiver.take_waiting() == 0:
                            starting = False
                            startup_s = done - build_start
                    else:
                        # An overrun is the previous sample's: later than the interval to this one.
                        if previous is not None and previous[1] > sample.time - previous[0]:
                            overruns += 1
                        lateness.add(done, late)
                        previous = (sample.time, late)
                    recorder.append_sample(sample)
                    recorder.append_timing(sample.seq, sample.time, arrival, done)
                    last_accept_wall = done
                    stale = False
            now = clock.now()
            if live is not None and not stale and now - last_accept_wall > options.stale_after_s:
                stale = True
                stale_periods += 1
            if now >= next_publish:
                if live is not None:
                    live.core.check()  # a diverged twin stops here, not its recording
                if publisher is not None:
                    status = "starting" if live is None else ("stale" if stale else "ok")
                    row = {} if live is None else live.rows.latest
                    result = _result(result_seq, status, live, row, lateness.recent_p99(now), gate,
                                     real_time_factor=_stepping_factor(live, stepping_s))
                    publisher.sendto(encode_result(result), options.publish)
                    result_seq += 1
                next_publish = max(next_publish + period, now)
    finally:
        if starting and startup_samples:  # stopped before it caught up: as long as it lasted
            startup_s = last_accept_wall - build_start
        wall = clock.now() - started
        simulated = 0.0 if live is None else live.core.time - live.core.t0
        summary = LiveSummary(
            counters=gate.counts(), overruns=overruns, lateness_s=lateness.summary(),
            real_time_factor=stepping_s / simulated if simulated > 0 else math.nan, simulated_s=simulated,
            wall_s=wall, stale_periods=stale_periods, backend=options.twin.backend,
            hydraulics=options.twin.hydraulics, overflowed=receiver.overflowed, unprocessed=receiver.backlog,
            startup_s=startup_s, startup_samples=startup_samples, startup_lateness_max_s=startup_max,
        )
        try:
            recorder.close(summary.as_dict())
        finally:
            receiver.close()
            if publisher is not None:
                publisher.close()
            if live is not None:
                live.close()
    return summary


RESULT_STATE = ("slew_angle", "luff_angle", "cable_length", "grab_x", "grab_y", "grab_z",
                "swing_tangential", "swing_radial")


def _result(seq: int, status: str, live: _LiveTwin | None, row: dict[str, float], p99: float,
            gate: StreamGate, real_time_factor: float | None = None) -> dict:
    result = {"seq": seq, "time": None if live is None else live.core.time, "status": status}
    for name in RESULT_STATE:
        result[name] = row.get(name)
    if live is not None and row:
        result["freq_tangential"], result["freq_radial"] = live.frequencies.at(row["cable_length"], row["luff_angle"])
    else:
        result["freq_tangential"] = result["freq_radial"] = None
    estimate = None if live is None else live.estimate
    result["est_swing_tangential"] = None if estimate is None else estimate.swing_tangential
    result["est_swing_radial"] = None if estimate is None else estimate.swing_radial
    if live is not None and live.damping is not None:
        result["valve_slew_command"] = live.command
    result["lateness_p99"] = p99
    result.update(gate.counts())
    # For a view (grabtwin view): the slew pressure difference p_slew_a - p_slew_b,
    # simulated and recorded (the last accepted sample's), and the real-time factor.
    if row.keys() >= {"p_slew_a", "p_slew_b"}:
        result["dp_slew"] = row["p_slew_a"] - row["p_slew_b"]
    recorded = {} if live is None else live.last_values
    if recorded.keys() >= {"p_slew_a", "p_slew_b"}:
        result["dp_slew_recorded"] = recorded["p_slew_a"] - recorded["p_slew_b"]
    result["real_time_factor"] = real_time_factor
    return result


def _stepping_factor(live: _LiveTwin | None, stepping_s: float) -> float | None:
    """Wall time spent stepping per simulated second so far (the summary's real_time_factor)."""
    if live is None or not live.core.time > live.core.t0:
        return None
    return stepping_s / (live.core.time - live.core.t0)
