"""The view's server: a viser server (HTTP and websocket, its own prebuilt
client: nothing fetched from elsewhere) with the machine's scene and the
panels, fed by a source.

A live source is read on the view's own thread: each datagram the twin
publishes is shown as it comes (at most MAX_RATE_HZ; what comes faster is
kept for the traces and shown with the next update). A timeline (a
recording or a replayed log) is shown at the time of a slider, which
``play`` moves at the pace of the wall clock.

Nothing here runs in the twin's process: the twin only sends its results.
"""

from __future__ import annotations

import collections
import contextlib
import io
import math
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np

from grabtwin.view import panels
from grabtwin.view.scene import MachineScene
from grabtwin.view.source import LiveSource, Timeline

MAX_RATE_HZ = 25.0  # updates per second to the browser, at most: above the twin's publish rate (20 Hz in the
# benchmark), so that each result is sent as it comes (a lower cap would make the results wait, and at 20 Hz
# published a cap of 12 showed every other result: 10 updates/s)
SLOW_RATE_HZ = 2.0  # the spectrum and the top view, at most
PLAY_RATE_HZ = 20.0  # playback steps per second of wall time
HISTORY_S = 60.0  # machine seconds of live results kept for the traces
PATH_S = 60.0  # machine seconds of grab path in the top view and on the ground


@dataclass(frozen=True)
class ViewOptions:
    host: str = "127.0.0.1"
    port: int = 8080  # 0: any free port (the one taken is printed)
    speed: float = 1.0  # playback of a timeline, machine seconds per wall second


def _free_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class _Rate:
    """Updates per second over the last two seconds of wall time."""

    def __init__(self):
        self._times: collections.deque[float] = collections.deque()

    def tick(self, now: float) -> None:
        self._times.append(now)
        while self._times and self._times[0] < now - 2.0:
            self._times.popleft()

    def hz(self) -> float:
        return max(len(self._times) - 1, 0) / 2.0


class View:
    """The page: scene and panels in one viser server, and what moves them."""

    def __init__(self, server, urdf_text: str, *, timeline: Timeline | None, frequency_map=None):
        self.server = server
        gui = server.gui
        # Lit by two lights alone (no environment map, not viser's two default lights, no shadows): each light
        # is work for every pixel of every frame, which a software renderer (SwiftShader) pays in full.
        server.scene.configure_environment_map(None)
        server.scene.configure_default_lights(enabled=False, cast_shadow=False)
        server.scene.add_light_ambient("/light/ambient", intensity=1.2)
        server.scene.add_light_directional("/light/sun", intensity=1.5, position=(-20.0, -30.0, 40.0))
        server.scene.set_up_direction("+z")
        server.initial_camera.position = (-12.0, -24.0, 17.0)
        server.initial_camera.look_at = (6.0, 2.0, 8.0)
        self.scene = MachineScene(server, urdf_text)
        self.timeline = timeline
        self.frequency_map = frequency_map
        self._lock = threading.Lock()
        self._rate = _Rate()
        self._last_slow = -math.inf
        self.updates = 0
        gui.configure_theme(control_layout="fixed", control_width="large", dark_mode=False, show_logo=False,
                            show_share_button=False)  # sharing would go through viser's servers
        self.slider = self.play_button = None
        if timeline is not None:
            t0, t1 = float(timeline.time[0]), float(timeline.time[-1])
            self.slider = gui.add_slider("time [s]", min=round(t0, 2), max=round(t1, 2), step=0.01,
                                         initial_value=round(t0, 2), order=0)
            self.play_button = gui.add_button("play", order=0.5)
            self.playing = False
            self.slider.on_update(lambda _event: self.show_time(self.slider.value))
            self.play_button.on_click(lambda _event: self.toggle_play())
        self.readout = gui.add_markdown("waiting for the twin's results …", order=1)
        self.health = gui.add_markdown("", order=2)
        self.dp_plot = panels.TracePlot(gui, "Δp_slew", panels.DP_SERIES, scale=1 / panels.BAR, unit="bar", order=10)
        self.swing_plot = panels.TracePlot(gui, "swing", panels.SWING_SERIES, unit="m", order=11)
        self.cable_plot = panels.TracePlot(gui, "cable length", panels.CABLE_SERIES, unit="m", order=12)
        self.spectrum = panels.SpectrumPlot(gui, order=13)
        self.top_view = panels.TopView(gui, order=14)

    # -- one update ----------------------------------------------------------

    def render(self, frame: dict, window: dict[str, np.ndarray], health: dict, *, slow_too: bool = False) -> None:
        now = time.monotonic()
        slow = slow_too or now - self._last_slow >= 1.0 / SLOW_RATE_HZ
        with self._lock, self.server.atomic():
            self._rate.tick(now)
            self.scene.update(frame)
            self.readout.content = panels.readout_text(frame)
            self.health.content = panels.health_text(health, self._rate.hz())
            self.dp_plot.update(window)
            self.swing_plot.update(window)
            self.cable_plot.update(window)
            if slow:
                self._last_slow = now
                self.spectrum.update(window, frame)
                path = self._path(window)
                self.scene.set_path(path)
                self.top_view.update(path)
            self.updates += 1
        self.server.flush()  # sent now, not at the end of viser's next 1/60 s window

    @staticmethod
    def _path(window: dict[str, np.ndarray]) -> list[tuple[float, float]]:
        if "grab_x" not in window or "grab_y" not in window:
            return []
        t, x, y = window["time"], window["grab_x"], window["grab_y"]
        keep = np.isfinite(x) & np.isfinite(y) & (t > t[-1] - PATH_S if len(t) else True)
        x, y = x[keep], y[keep]
        step = max(1, len(x) // 400)
        return list(zip(x[::step].tolist(), y[::step].tolist()))

    # -- a timeline ----------------------------------------------------------

    def show_time(self, t: float) -> None:
        tl = self.timeline
        frame = tl.frame_at(t)
        if self.frequency_map is not None and math.isfinite(frame.get("cable_length", math.nan)):
            frame["freq_tangential"], frame["freq_radial"] = self.frequency_map.at(
                frame["cable_length"], frame["luff_angle"])
        window = tl.window(t, max(panels.TRACE_WINDOW_S, panels.SPECTRUM_WINDOW_S, PATH_S))
        health = dict(tl.health)
        if "lateness" in frame:
            health["lateness_now"] = frame["lateness"]
        self.render(frame, window, health, slow_too=not getattr(self, "playing", False))

    def toggle_play(self) -> None:
        self.playing = not self.playing
        if self.playing and self.slider.value >= self.slider.max - 1e-9:
            self.slider.value = self.slider.min  # played to the end: from the start again
        self.play_button.label = "pause" if self.playing else "play"


class _History:
    """The live results of the last HISTORY_S machine seconds, as columns
    (one growing list per key: appending a result is a few list appends,
    the window a numpy array per key, only when an update is drawn)."""

    def __init__(self):
        self.columns: dict[str, collections.deque] = {}
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def clear(self) -> None:
        self.columns.clear()
        self.n = 0

    @property
    def last_time(self) -> float:
        return self.columns["time"][-1] if self.n else math.nan

    def append(self, frame: dict) -> None:
        if self.n and frame["time"] < self.last_time:
            self.clear()  # the twin was restarted: a new run
        for key, value in frame.items():
            if key != "status" and key not in self.columns:
                self.columns[key] = collections.deque([math.nan] * self.n)
        for key, column in self.columns.items():
            column.append(frame.get(key, math.nan))
        self.n += 1
        oldest = self.columns["time"]
        while self.n > 1 and oldest[0] < oldest[-1] - HISTORY_S:
            for column in self.columns.values():
                column.popleft()
            self.n -= 1

    def window(self) -> dict[str, np.ndarray]:
        return {k: np.fromiter(v, dtype=float, count=self.n) for k, v in self.columns.items()}


def run_live(view: View, source: LiveSource, stop: threading.Event) -> None:
    """Show the results as they come until stop is set."""
    history = _History()
    latest: dict | None = None
    latest_timed: dict | None = None
    pending = False
    last_render = -math.inf
    while not stop.is_set():
        wait = 0.05
        if pending:
            wait = max(0.0, last_render + 1.0 / MAX_RATE_HZ - time.monotonic())
        for frame in source.receive(wait):
            latest = frame
            if math.isfinite(frame.get("time", math.nan)):
                history.append(frame)
                latest_timed = frame
            pending = True
        if pending and time.monotonic() - last_render >= 1.0 / MAX_RATE_HZ:
            view.render(latest_timed or latest, history.window() if len(history) else {}, latest)
            last_render = time.monotonic()
            pending = False


def run_timeline(view: View, stop: threading.Event, speed: float) -> None:
    """Play the timeline while `play` is on, until stop is set."""
    view.show_time(view.slider.value)
    period = 1.0 / PLAY_RATE_HZ
    last = time.monotonic()
    while not stop.wait(period):
        now = time.monotonic()
        if view.playing:
            t = min(view.slider.value + (now - last) * speed, view.slider.max)
            view.slider.value = round(t, 2)  # its callback shows it
            if t >= view.slider.max:
                view.toggle_play()
        last = now


def serve(source: str, *, datasheet, options: ViewOptions = ViewOptions(), replay_options=None,
          stop: threading.Event | None = None, ready=None) -> None:
    """Serve the view of SOURCE (udp://HOST:PORT, a recording directory or
    a machine log) until `stop` is set; ``ready(url)`` once the page is up.
    `datasheet`: a path or a loaded Datasheet, the machine the scene shows."""
    import viser

    from grabtwin.io.datasheet import Datasheet, load_datasheet
    from grabtwin.model.parameters import mechanical_model
    from grabtwin.model.urdf import urdf_string
    from grabtwin.twin.replay import ReplayOptions
    from grabtwin.view.source import open_source

    ds = datasheet if isinstance(datasheet, Datasheet) else load_datasheet(datasheet)
    replay_options = replay_options or ReplayOptions()
    stop = stop or threading.Event()
    src = open_source(source, ds, replay_options)
    timeline = src if isinstance(src, Timeline) else None
    cable = float(timeline.columns["cable_length"][0]) if timeline is not None else 10.0
    model = mechanical_model(ds, cable, replay_options.model)
    frequency_map = None
    if timeline is not None:
        from grabtwin.twin.swing_modes import SwingFrequencyMap

        frequency_map = SwingFrequencyMap.for_twin(ds, model, float(timeline.columns["luff_angle"][0]),
                                                   replay_options)
    port = options.port or _free_port(options.host)
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner; the view prints one line
        server = viser.ViserServer(host=options.host, port=port, verbose=False)
    try:
        view = View(server, urdf_string(model), timeline=timeline, frequency_map=frequency_map)
        if ready is not None:
            ready(f"http://{options.host}:{server.get_port()}")
        if timeline is not None:
            run_timeline(view, stop, options.speed)
        else:
            run_live(view, src, stop)
    finally:
        if timeline is None:
            src.close()
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
