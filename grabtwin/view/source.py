"""What `grabtwin view` shows, from one of three SOURCE kinds, as one kind of
frame: a dict of the published result's keys (docs/spec/live-stream.md,
"Twin -> subscriber: results"), SI, with `time` the machine time.

- ``udp://HOST:PORT``: a live twin's publish address. The view listens
  there (what ``grabtwin live --publish HOST:PORT`` sends to) and takes the
  results as they come: a LiveSource.
- a recording directory (what ``grabtwin live --out DIR`` writes): the
  twin's simulated log beside the accepted samples, read whole: a Timeline.
- a machine log (CSV or Parquet): it has no simulated columns, so it is
  replayed on the twin here, in the view's process (grabtwin.replay, zero-
  phase references as ``grabtwin simulate`` has them): a Timeline.

Besides the spec's keys a frame may hold ``dp_slew`` (the simulated slew
pressure difference p_slew_a - p_slew_b) and ``dp_slew_recorded`` (the
machine's), ``real_time_factor`` and the estimates ``est_swing_tangential``
/ ``est_swing_radial``: each is shown when a frame has it, never required.
"""

from __future__ import annotations

import json
import math
import socket
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grabtwin.cli_args import BadInput

# Keys a frame may carry, in the order the view lists them.
STATE_KEYS = ("slew_angle", "luff_angle", "cable_length", "grab_x", "grab_y", "grab_z",
              "swing_tangential", "swing_radial")
OPTIONAL_KEYS = ("dp_slew", "dp_slew_recorded", "est_swing_tangential", "est_swing_radial",
                 "freq_tangential", "freq_radial")
COUNTER_KEYS = ("accepted", "malformed", "duplicate", "lost")
RECV_BYTES = 65536


def _number(value) -> float:
    """A result's value as a float: NaN for null, a string or anything else."""
    if type(value) in (int, float):
        return float(value)
    return math.nan


def parse_result(data: bytes) -> dict | None:
    """One published datagram as a frame; None if it is not a JSON object
    with a numeric `time` (a "starting" result has none: the twin has not
    simulated yet) — but a starting result still gives its status."""
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    if type(obj) is not dict:
        return None
    frame: dict = {key: _number(value) for key, value in obj.items() if key != "status"}
    status = obj.get("status")
    frame["status"] = status if isinstance(status, str) else "?"
    return frame


class LiveSource:
    """The view's UDP socket at a live twin's publish address."""

    kind = "live"

    def __init__(self, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise BadInput(f"SOURCE udp://{host}:{port}: cannot listen there: {exc.strerror or exc}") from None
        self.address = self.sock.getsockname()[:2]

    def receive(self, timeout_s: float) -> list[dict]:
        """Every result waiting (at least one, or none if none came within
        timeout_s), oldest first."""
        frames: list[dict] = []
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(RECV_BYTES)
        except (TimeoutError, socket.timeout, BlockingIOError):
            return frames
        except OSError:
            return frames  # closed under us: the view is stopping
        self.sock.setblocking(False)
        while True:
            frame = parse_result(data)
            if frame is not None:
                frames.append(frame)
            try:
                data = self.sock.recv(RECV_BYTES)
            except (BlockingIOError, OSError):
                break
        return frames

    def close(self) -> None:
        self.sock.close()


@dataclass
class Timeline:
    """A whole run known in advance: columns of frames at the recorded times
    (`time` increasing), and what is known of its run (`health`)."""

    kind: str  # "recording" or "log"
    path: str
    columns: dict[str, np.ndarray]
    health: dict = field(default_factory=dict)

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]

    def index_at(self, t: float) -> int:
        """The last frame at or before t (the first before the start)."""
        i = int(np.searchsorted(self.time, t, side="right")) - 1
        return min(max(i, 0), len(self.time) - 1)

    def frame_at(self, t: float) -> dict:
        i = self.index_at(t)
        return {name: float(values[i]) for name, values in self.columns.items()}

    def window(self, t: float, span_s: float, max_points: int = 800) -> dict[str, np.ndarray]:
        """The columns over (t - span_s, t], at most max_points rows (every k-th)."""
        time = self.time
        i1 = self.index_at(t) + 1
        i0 = int(np.searchsorted(time, time[i1 - 1] - span_s, side="left"))
        step = max(1, (i1 - i0) // max_points)
        return {name: values[i0:i1:step] for name, values in self.columns.items()}


def _dp(log, name_a: str = "p_slew_a", name_b: str = "p_slew_b") -> np.ndarray | None:
    if log.has(name_a) and log.has(name_b):
        return np.asarray(log[name_a], dtype=float) - np.asarray(log[name_b], dtype=float)
    return None


def _on_times(values: np.ndarray, from_time: np.ndarray, to_time: np.ndarray) -> np.ndarray:
    if len(from_time) == len(to_time) and np.array_equal(from_time, to_time):
        return np.asarray(values, dtype=float)
    return np.interp(to_time, from_time, np.asarray(values, dtype=float))


def _recording(root: Path, ds, model) -> Timeline:
    from grabtwin.live.recorder import read_recording

    rec = read_recording(root)
    twin = rec.twin
    time = np.asarray(twin.time, dtype=float)
    columns: dict[str, np.ndarray] = {"time": time}
    for name in (*STATE_KEYS, "est_swing_tangential", "est_swing_radial"):
        if twin.has(name):
            columns[name] = np.asarray(twin[name], dtype=float)
    if "swing_tangential" not in columns and all(twin.has(c) for c in ("grab_x", "grab_y")):
        _add_swing(columns, model)
    dp = _dp(twin)
    if dp is not None:
        columns["dp_slew"] = dp
    dp_recorded = _dp(rec.input)
    if dp_recorded is not None:
        columns["dp_slew_recorded"] = _on_times(dp_recorded, np.asarray(rec.input.time, float), time)
    timing = rec.timing
    if "lateness_s" in timing and len(timing["lateness_s"]):
        columns["lateness"] = _on_times(timing["lateness_s"], np.asarray(timing["time"], float), time)
    summary = rec.summary or {}
    health = {"status": "recorded" if rec.summary is not None else "recorded (no clean shutdown)"}
    for key in ("lateness_p99_s", "real_time_factor", *COUNTER_KEYS, "overruns", "backend"):
        if key in summary:
            health[key] = summary[key]
    return Timeline("recording", str(root), columns, health)


def _add_swing(columns: dict[str, np.ndarray], model) -> None:
    from grabtwin.twin.simulated_log import swing_components

    columns["swing_tangential"], columns["swing_radial"] = swing_components(
        model, columns["slew_angle"], columns["luff_angle"], columns["grab_x"], columns["grab_y"])


def _replayed_log(path: Path, ds, options) -> Timeline:
    from grabtwin.io.machine_log import read_log
    from grabtwin.model.parameters import mechanical_model
    from grabtwin.twin.replay import replay

    log = read_log(path)
    result = replay(ds, log, options)
    sim = result.columns
    time = np.asarray(sim["time"], dtype=float)
    columns: dict[str, np.ndarray] = {"time": time}
    for name in STATE_KEYS:
        if name in sim:
            columns[name] = np.asarray(sim[name], dtype=float)
    model = mechanical_model(ds, float(log["cable_length"][0]), options.model)
    _add_swing(columns, model)
    if "p_slew_a" in sim and "p_slew_b" in sim:
        columns["dp_slew"] = np.asarray(sim["p_slew_a"], float) - np.asarray(sim["p_slew_b"], float)
    dp_recorded = _dp(log)
    if dp_recorded is not None:
        columns["dp_slew_recorded"] = _on_times(dp_recorded, np.asarray(log.time, float), time)
    health = {"status": "replayed", "real_time_factor": result.real_time_factor, "accepted": log.n_samples,
              "backend": result.backend}
    return Timeline("log", str(path), columns, health)


def default_datasheet(source: str) -> Path | None:
    """The datasheet beside a log with its name (as the bundled samples
    have them: NAME.csv and NAME.toml), None if there is none."""
    p = Path(source)
    candidate = p.with_suffix(".toml")
    return candidate if p.suffix.lower() in (".csv", ".parquet") and candidate.is_file() else None


def open_source(source: str, ds, options=None):
    """SOURCE -> LiveSource (udp://HOST:PORT) or Timeline (a recording
    directory or a machine log). BadInput names SOURCE and the problem."""
    from grabtwin.live.protocol import BadAddress, parse_address
    from grabtwin.model.parameters import mechanical_model
    from grabtwin.twin.replay import ReplayOptions

    options = options or ReplayOptions()
    if source.startswith("udp://"):
        try:
            host, port = parse_address(source[len("udp://"):])
        except BadAddress as exc:
            raise BadInput(f"SOURCE {source}: {exc}") from None
        return LiveSource(host, port)
    if "://" in source:
        raise BadInput(f"SOURCE {source!r}: not udp://HOST:PORT, a recording directory or a machine log")
    path = Path(source)
    if path.is_dir() and path.suffix.lower() != ".parquet":
        if not (path / "twin.parquet").exists():
            raise BadInput(f"SOURCE {source}: not a recording directory (no twin.parquet; "
                           f"grabtwin live --out DIR writes one)")
        return _recording(path, ds, mechanical_model(ds, 10.0, options.model))
    if not path.exists():
        raise BadInput(f"SOURCE {source}: no such file or directory")
    if path.suffix.lower() not in (".csv", ".parquet"):
        raise BadInput(f"SOURCE {source}: not a machine log (.csv or .parquet), a recording directory "
                       f"or udp://HOST:PORT")
    return _replayed_log(path, ds, options)
