"""The GUI beside the 3D scene: the readout of the present frame, the
runtime's health, the time traces (uPlot), the spectrum of the last window
with the swing frequency marked (uPlot) and the grab's path seen from above
(plotly, its bundled plotly.min.js sent by viser: nothing from a CDN).

Every panel takes a frame (a dict of the published keys, SI) or a window of
them (dict of arrays) and formats it; the page's text is what the tests
read, so its format is kept stable: ``t 12.345 s``, ``cable 5.000 m``,
``Δp_slew rec 12.34 bar`` ...
"""

from __future__ import annotations

import math

import numpy as np

from grabtwin.view.spectrum import FREQ_GRID, on_grid

TRACE_WINDOW_S = 60.0  # seconds of machine time the traces show
TRACE_BUCKET_S = TRACE_WINDOW_S / 400  # a trace sends at most one sample per bucket (400 over the window;
# the panel is about 300 px wide): a fixed grid of machine time, so the samples kept do not shift between updates
SPECTRUM_WINDOW_S = 30.0  # the "last window" of the spectrum
BAR = 1e5

# (key, label, colour, dashed)
DP_SERIES = (("dp_slew_recorded", "recorded", "#444444", False), ("dp_slew", "simulated", "#d62728", False))
SWING_SERIES = (("swing_tangential", "tangential", "#1f77b4", False), ("swing_radial", "radial", "#ff7f0e", False),
                ("est_swing_tangential", "tangential est.", "#1f77b4", True),
                ("est_swing_radial", "radial est.", "#ff7f0e", True))
CABLE_SERIES = (("cable_length", "cable length", "#2ca02c", False),)


def _fmt(value, fmt: str, scale: float = 1.0, missing: str = "–") -> str:
    if value is None or not isinstance(value, (int, float)) or not math.isfinite(value):
        return missing
    return format(value * scale, fmt)


def readout_text(frame: dict) -> str:
    """The present frame as one markdown paragraph per group."""
    g = frame.get
    lines = [
        f"**t {_fmt(g('time'), '.3f')} s** · cable {_fmt(g('cable_length'), '.3f')} m · "
        f"slew {_fmt(g('slew_angle'), '.2f', 180 / math.pi)}° · luff {_fmt(g('luff_angle'), '.2f', 180 / math.pi)}°",
        f"Δp_slew rec {_fmt(g('dp_slew_recorded'), '.2f', 1 / BAR)} bar · sim {_fmt(g('dp_slew'), '.2f', 1 / BAR)} bar",
        f"swing tan {_fmt(g('swing_tangential'), '.3f')} m · rad {_fmt(g('swing_radial'), '.3f')} m",
    ]
    if any(k in frame for k in ("est_swing_tangential", "est_swing_radial")):
        lines.append(f"estimated tan {_fmt(g('est_swing_tangential'), '.3f')} m · "
                     f"rad {_fmt(g('est_swing_radial'), '.3f')} m")
    lines.append(f"swing frequency tan {_fmt(g('freq_tangential'), '.4f')} Hz · "
                 f"rad {_fmt(g('freq_radial'), '.4f')} Hz")
    return "\n\n".join(lines)


def health_text(health: dict, view_rate_hz: float | None = None) -> str:
    g = health.get
    p99 = g("lateness_p99", g("lateness_p99_s"))
    lines = [f"**status {g('status', '?')}** · lateness p99 {_fmt(p99, '.2f', 1e3)} ms · "
             f"real-time factor {_fmt(g('real_time_factor'), '.3f')}"]
    counters = " · ".join(f"{k} {int(g(k))}" for k in ("accepted", "malformed", "duplicate", "lost", "overruns")
                          if isinstance(g(k), (int, float)) and math.isfinite(g(k)))
    if counters:
        lines.append(counters)
    if view_rate_hz is not None:
        lines.append(f"view {view_rate_hz:.1f} updates/s")
    return "\n\n".join(lines)


def thin(time: np.ndarray, bucket_s: float = TRACE_BUCKET_S) -> np.ndarray:
    """Which samples a trace sends: the first in each bucket_s of machine
    time, and the last."""
    if len(time) < 3:
        return np.ones(len(time), dtype=bool)
    cell = np.floor(time / bucket_s)
    keep = np.empty(len(time), dtype=bool)
    keep[0], keep[1:] = True, cell[1:] != cell[:-1]
    keep[-1] = True
    return keep


class TracePlot:
    """One uPlot panel of time traces; the series shown are those the
    window has (it is rebuilt when that set changes)."""

    def __init__(self, gui, title: str, series, scale: float = 1.0, unit: str = "", order: float | None = None):
        self.gui, self.title, self.series, self.scale, self.unit = gui, title, series, scale, unit
        self.order = order
        self.handle = None
        self.keys: tuple[str, ...] = ()

    def update(self, window: dict[str, np.ndarray]) -> None:
        time = window.get("time")
        if time is None or len(time) < 2:
            return
        present = tuple(k for k, *_ in self.series if k in window and np.isfinite(window[k]).any())
        if not present:
            return
        time = np.asarray(time, float)
        keep = thin(time)
        data = (time[keep], *(np.nan_to_num(np.asarray(window[k], float)[keep] * self.scale, nan=0.0)
                              for k in present))
        if present != self.keys or self.handle is None:
            if self.handle is not None:
                self.handle.remove()
            styles = {k: (label, colour, dashed) for k, label, colour, dashed in self.series}
            series = [{"label": "t [s]"}]
            for k in present:
                label, colour, dashed = styles[k]
                s = {"label": label, "stroke": colour, "width": 1.5}
                if dashed:
                    s["dash"] = [6, 4]
                series.append(s)
            self.handle = self.gui.add_uplot(
                data, tuple(series), title=f"{self.title} [{self.unit}]" if self.unit else self.title,
                scales={"x": {"time": False}}, aspect=3.2, order=self.order)
            self.keys = present
        else:
            self.handle.data = data


class SpectrumPlot:
    """The amplitude spectrum of the swing over the last window, with the
    twin's present swing frequency marked (a spike at it, as high as the
    highest amplitude; its value is in the readout).

    The plot is made once, on a fixed frequency axis (spectrum.FREQ_GRID,
    x range pinned) with fixed series, and only its data changes after:
    a moving x axis or a series relabelled at each update made viser's
    uPlot lose its x scale (an empty panel)."""

    SERIES = ({"label": "f [Hz]"}, {"label": "tangential", "stroke": "#1f77b4", "width": 1.5},
              {"label": "radial", "stroke": "#ff7f0e", "width": 1.5},
              {"label": "swing frequency", "stroke": "#2ca02c", "width": 2})

    def __init__(self, gui, order: float | None = None):
        self.gui, self.order = gui, order
        self.handle = None
        self.data: tuple[np.ndarray, ...] | None = None  # what the panel shows (the tests read it)
        self.freq_marked = math.nan

    def update(self, window: dict[str, np.ndarray], frame: dict) -> None:
        time = window.get("time")
        if time is None or "swing_tangential" not in window:
            return
        grid = FREQ_GRID
        a_tan = on_grid(time, window["swing_tangential"], window_s=SPECTRUM_WINDOW_S)
        if a_tan is None:
            return
        a_rad = None
        if "swing_radial" in window:
            a_rad = on_grid(time, window["swing_radial"], window_s=SPECTRUM_WINDOW_S)
        if a_rad is None:
            a_rad = np.zeros_like(grid)
        mark = np.zeros_like(grid)
        freq = frame.get("freq_tangential", math.nan)
        if isinstance(freq, (int, float)) and math.isfinite(freq) and grid[0] <= freq <= grid[-1]:
            mark[int(np.argmin(np.abs(grid - freq)))] = float(max(np.max(a_tan), np.max(a_rad), 1e-6))
            self.freq_marked = float(freq)
        else:
            self.freq_marked = math.nan
        self.data = (grid, a_tan, a_rad, mark)
        if self.handle is None:
            self.handle = self.gui.add_uplot(
                self.data, self.SERIES, title=f"spectrum of the last {SPECTRUM_WINDOW_S:.0f} s [m]",
                scales={"x": {"time": False, "range": (float(grid[0]), float(grid[-1]))}}, aspect=3.2,
                order=self.order)
        else:
            self.handle.data = self.data


class TopView:
    """The grab's path seen from above (plotly scatter, equal axes), with
    the slew axis and the present grab marked."""

    def __init__(self, gui, order: float | None = None):
        import plotly.graph_objects as go

        self._go = go
        self.gui, self.order = gui, order
        fig = go.Figure()
        fig.add_scatter(x=[], y=[], mode="lines", name="path", line={"color": "#c82828", "width": 1.5})
        fig.add_scatter(x=[], y=[], mode="markers", name="grab", marker={"color": "#2858c8", "size": 9})
        fig.add_scatter(x=[0.0], y=[0.0], mode="markers", name="slew axis",
                        marker={"color": "#555555", "size": 7, "symbol": "x"})
        fig.update_layout(title={"text": "grab path, seen from above [m]", "font": {"size": 12}},
                          margin={"l": 40, "r": 10, "t": 30, "b": 30}, showlegend=False, height=230,
                          yaxis={"scaleanchor": "x", "scaleratio": 1}, plot_bgcolor="#f6f6f6")
        self.figure = fig
        self.handle = gui.add_plotly(fig, aspect=1.2, order=order)

    def update(self, path: list[tuple[float, float]]) -> None:
        if not path:
            return
        xs, ys = [p[0] for p in path], [p[1] for p in path]
        fig = self.figure
        fig.data[0].x, fig.data[0].y = xs, ys
        fig.data[1].x, fig.data[1].y = xs[-1:], ys[-1:]
        self.handle.figure = fig
