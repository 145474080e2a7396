"""``grabtwin view`` in a real browser: playwright driving Debian's headless
chromium (WebGL on SwiftShader). Where chromium is absent these tests fail,
saying how to install it; they never skip.

One live session (module fixture): ``grabtwin stream`` plays a bundled
sample to ``grabtwin live``, which publishes to ``grabtwin view udp://...``;
the browser watches it. Then its recording is viewed offline with the slider.
The README's screenshot (docs/images/view.png) is written by this run.
"""

from __future__ import annotations

import io
import math
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLE_DIR, ready_line

DATASHEET = SAMPLE_DIR / "sample-01-slew90-L05.toml"
LOG = SAMPLE_DIR / "sample-01-slew90-L05.csv"
CLI = [sys.executable, "-m", "grabtwin.cli"]
SCREENSHOT = Path(__file__).resolve().parents[1] / "docs" / "images" / "view.png"
VIEWPORT = {"width": 1500, "height": 1100}
STREAM_SPEED = "2"  # the slew starts 3.5 s into the sample; the 80 s log streams for 40 s
FREE_SWING_BY_S = 55.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_view(source: str, *extra: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([*CLI, "view", source, "--datasheet", str(DATASHEET), "--port", "0", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = ready_line(proc)  # the contract: one line, flushed, when the page is up
    assert line.startswith("serving http://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() is not None else "")
    return proc, line.split()[1]


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def browser():
    from grabtwin.view.browser import BrowserMissing, chromium_path, launch

    try:
        chromium_path()
    except BrowserMissing as exc:
        pytest.fail(str(exc), pytrace=False)  # never a skip: the suite needs the browser
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


def open_page(browser, url: str):
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(url)
    page.wait_for_selector("canvas", timeout=30_000)
    return page


def scene_canvas(page):
    """The 3D canvas: the largest canvas on the page (the traces' are small)."""
    canvases = page.locator("canvas")
    best, area = None, 0.0
    for k in range(canvases.count()):
        box = canvases.nth(k).bounding_box()
        if box and box["width"] * box["height"] > area:
            best, area = canvases.nth(k), box["width"] * box["height"]
    return best


def pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def not_blank(img: np.ndarray) -> bool:
    packed = (img[..., 0].astype(np.int32) << 16) | (img[..., 1].astype(np.int32) << 8) | img[..., 2]
    return float(img.std()) > 5.0 and len(np.unique(packed)) > 20


SPECTRUM_STATE = """() => {
  const charts = Object.values((window.__viserTestpoints || {}).uplots || {}).map(v => v.chart);
  const c = charts.find(c => (c.root.querySelector('.u-title') || {}).textContent?.startsWith('spectrum'));
  if (!c) return null;
  const box = c.root.getBoundingClientRect();
  return {x: [c.scales.x.min, c.scales.x.max], labels: c.series.map(s => s.label),
          data: c.data.map(d => Array.from(d)), box: [box.x, box.y, box.width, box.height]};
}"""


def spectrum_drawn(page, freq_hz: float) -> dict:
    """The spectrum panel's uPlot (viser's test point): a fixed x axis, a
    non-zero spectrum, the swing frequency marked where the readout has it,
    and the tangential curve's blue on the screen."""
    state = page.evaluate(SPECTRUM_STATE)
    assert state is not None, "no spectrum panel"
    f, tangential, radial, mark = (np.asarray(d, float) for d in state["data"])
    assert state["x"] == [0.0, 1.0] and len(f) > 100, state["x"]
    assert np.all(np.isfinite(tangential)) and tangential.max() > 1e-3, tangential.max()
    assert f[np.argmax(mark)] == pytest.approx(freq_hz, abs=0.006) and mark.max() >= tangential.max()
    x, y, w, h = (int(v) for v in state["box"])
    panel = pixels(page.screenshot(clip={"x": x, "y": y, "width": w, "height": h}))
    blue = (np.abs(panel - np.array([0x1F, 0x77, 0xB4])).sum(axis=2) < 60).sum()
    assert blue > 40, f"the spectrum's curve is not on the screen ({blue} blue pixels)"
    return state


def changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    return int((np.abs(a - b).sum(axis=2) > 30).sum())


def crops(page, *locators) -> list[np.ndarray]:
    """One screenshot of the page, cut to each element's box (one capture: they are slow in software GL)."""
    img = pixels(page.screenshot())
    out = []
    for locator in locators:
        box = locator.bounding_box()
        x0, y0 = int(box["x"]), int(box["y"])
        out.append(img[y0:y0 + int(box["height"]), x0:x0 + int(box["width"])])
    return out


def readout(page) -> dict[str, float]:
    """The numbers of the page's readout, by name."""
    text = page.inner_text("body")
    found = {}
    for name, pattern in (("time", r"\bt (-?[\d.]+) s"), ("cable_length", r"cable (-?[\d.]+) m"),
                          ("dp_slew_recorded", r"Δp_slew rec (-?[\d.]+) bar"), ("dp_slew", r"sim (-?[\d.]+) bar"),
                          ("swing_tangential", r"swing tan (-?[\d.]+) m"),
                          ("freq_tangential", r"swing frequency tan (-?[\d.]+) Hz"),
                          ("accepted", r"accepted (\d+)"), ("updates", r"view ([\d.]+) updates/s")):
        m = re.search(pattern, text)
        if m:
            found[name] = float(m.group(1))
    found["status"] = (re.search(r"status (\w+)", text) or [None, None])[1]
    return found


def wait_for(page, predicate, timeout_s: float = 30.0, what: str = "") -> dict:
    deadline = time.monotonic() + timeout_s
    values = {}
    while time.monotonic() < deadline:
        values = readout(page)
        if predicate(values):
            return values
        time.sleep(0.1)
    raise AssertionError(f"page never showed {what}: last readout {values}")


@pytest.fixture(scope="module")
def live_session(browser, tmp_path_factory):
    """stream -> live -> view, watched in the browser; what was seen, and the recording."""
    out = tmp_path_factory.mktemp("view-live") / "recording"
    udp = _free_udp_port()
    view = live = streamer = None
    seen: dict = {"clock": []}

    def mark(what):
        seen["clock"].append((what, round(time.monotonic() - t0, 2)))

    t0 = time.monotonic()
    try:
        # Both start at once (each takes seconds to import its engine).
        view = subprocess.Popen([*CLI, "view", f"udp://127.0.0.1:{udp}", "--datasheet", str(DATASHEET), "--port", "0"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        live = subprocess.Popen([*CLI, "live", str(DATASHEET), "--listen", "127.0.0.1:0", "--out", str(out),
                                 "--publish", f"127.0.0.1:{udp}", "--publish-rate", "20"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = ready_line(view)
        assert line.startswith("serving http://127.0.0.1:"), (line, view.stderr.read() if view.poll() is not None else "")
        url = line.split()[1]
        line = ready_line(live)
        assert line.startswith("listening on udp://"), (line, live.stderr.read() if live.poll() is not None else "")
        port = int(line.strip().rsplit(":", 1)[1])
        page = open_page(browser, url)
        seen["loaded"] = page.title()
        mark("loaded")
        streamer = subprocess.Popen([*CLI, "stream", str(LOG), "--to", f"127.0.0.1:{port}", "--speed", STREAM_SPEED],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        first = wait_for(page, lambda v: v.get("status") == "ok" and v.get("time", 0) > 0.5, what="status ok")
        seen["first"] = first
        mark("first")
        # The readouts come before the screenshots: a screenshot in software GL
        # took 12 s on a loaded CI host, long enough for the stream to end.
        seen["second"] = wait_for(page, lambda v: v.get("time", 0) > first["time"] + 2.0, what="the time advance")
        seen["late"] = wait_for(page, lambda v: v.get("time", 0) > seen["second"]["time"], what="a later update")
        mark("second")
        canvas, swing = scene_canvas(page), page.locator("text=swing [m]").locator("xpath=..")
        seen["scene_a"], seen["swing_plot_a"] = crops(page, canvas, swing)
        time.sleep(1.5)  # mid-slew: the grab swings, the traces grow
        seen["scene_b"], seen["swing_plot_b"] = crops(page, canvas, swing)
        mark("crops")
        # The "software WebGL" (SwiftShader) notice: true, and not for the README.
        # Closed in the page itself: a playwright click waits for navigations
        # that the click may schedule, and timed out on a loaded machine.
        page.evaluate("document.querySelectorAll('.mantine-Notification-closeButton').forEach(b => b.click())")
        time.sleep(0.5)
        SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SCREENSHOT))
        seen["spectrum"] = spectrum_drawn(page, readout(page)["freq_tangential"])
        mark("screenshot")
        # The slew ends at 21.5 s of the log: by 55 s the spectrum's window
        # (the last 30 s) holds the free swing alone.
        wait_for(page, lambda v: v.get("time", 0) > FREE_SWING_BY_S, timeout_s=60.0, what="the free swing")
        seen["spectrum_free"] = spectrum_drawn(page, readout(page)["freq_tangential"])
        mark("free swing")
        stop(streamer)
        # The stream stopped: the twin goes stale and says so; the page shows
        # the last result, whose values the recording holds.
        seen["stale"] = wait_for(page, lambda v: v.get("status") == "stale", what="status stale")
        mark("stale")
        page.close()
    finally:
        for proc in (streamer, live, view):
            if proc is not None:
                stop(proc)
    seen["view_stderr"] = view.stderr.read()
    seen["recording"] = out
    return seen


def test_the_page_loads_and_the_scene_draws_the_machine(live_session):
    a, b = live_session["scene_a"], live_session["scene_b"]
    assert not_blank(a) and not_blank(b), "the 3D canvas is blank"
    assert changed_pixels(a, b) > 200, "the 3D scene did not change as the grab swung"


def test_traces_update_while_the_sample_streams_through_live(live_session):
    first, second, late = live_session["first"], live_session["second"], live_session["late"]
    assert second["time"] > first["time"] + 2.0 and late["time"] > second["time"]
    assert second["accepted"] > first["accepted"]
    assert changed_pixels(live_session["swing_plot_a"], live_session["swing_plot_b"]) > 50
    assert SCREENSHOT.exists() and SCREENSHOT.stat().st_size > 20_000


def test_the_spectrum_draws_with_the_swing_frequency_marked(live_session):
    # spectrum_drawn checked it on the page at the screenshot: a fixed axis,
    # a non-zero curve on screen, the mark at the readout's swing frequency.
    assert live_session["spectrum"]["labels"][-1] == "swing frequency"
    # In the free swing the spectrum's peak is the grab's pendulum swing (not
    # a trend or noise), where the mark says: within 0.02 Hz (the 30 s window
    # resolves 0.033 Hz). Mid-slew (the screenshot) the window holds the
    # slew's forced motion beside it, so the peak is checked here.
    state = live_session["spectrum_free"]
    f, tangential, mark = (np.asarray(state["data"][k]) for k in (0, 1, 3))
    band = (f > 0.05) & (f < 0.5)
    peak = f[band][np.argmax(tangential[band])]
    assert tangential[band].max() == tangential.max()
    assert peak == pytest.approx(f[np.argmax(mark)], abs=0.02)
    assert state["labels"][-1] == "swing frequency"


def test_a_value_on_the_page_equals_the_recordings(live_session):
    from grabtwin.live.recorder import read_recording

    shown = live_session["stale"]
    rec = read_recording(live_session["recording"])
    t = np.asarray(rec.input.time)
    # The result's time is the twin's, on its step grid (2 ms) at or after the last sample's.
    i = int(np.searchsorted(t, shown["time"] + 5e-4, side="right")) - 1
    assert 0.0 <= shown["time"] - t[i] < 2.5e-3, (shown, t[-3:])
    dp = (rec.input["p_slew_a"][i] - rec.input["p_slew_b"][i]) / 1e5
    assert shown["dp_slew_recorded"] == pytest.approx(round(dp, 2), abs=0.006)
    assert shown["cable_length"] == pytest.approx(round(float(rec.twin["cable_length"][i]), 3), abs=0.0006)


def test_a_recording_viewed_offline_with_the_slider(browser, live_session):
    from grabtwin.live.recorder import read_recording

    rec = read_recording(live_session["recording"])
    twin_t = np.asarray(rec.twin.time)
    view, url = start_view(str(live_session["recording"]))
    try:
        page = open_page(browser, url)
        at_start = wait_for(page, lambda v: "time" in v and v.get("status") == "recorded", what="the recording")
        canvas = scene_canvas(page)
        before = pixels(canvas.screenshot())
        span = float(twin_t[-1] - twin_t[0])
        for target in (round(float(twin_t[0]) + 0.5 * span, 2), round(float(twin_t[0]) + 0.9 * span, 2)):
            box = page.locator("input.mantine-NumberInput-input, .mantine-NumberInput-root input").first
            box.fill(f"{target:.2f}")
            box.press("Enter")
            shown = wait_for(page, lambda v: abs(v.get("time", -1) - target) < 0.05, what=f"t near {target}")
            i = int(np.argmin(np.abs(twin_t - shown["time"])))  # the recorded sample shown
            assert shown["time"] == pytest.approx(round(float(twin_t[i]), 3), abs=6e-4)
            dp = (rec.input["p_slew_a"][i] - rec.input["p_slew_b"][i]) / 1e5
            assert shown["dp_slew_recorded"] == pytest.approx(round(float(dp), 2), abs=0.006)
            assert shown["swing_tangential"] == pytest.approx(round(float(rec.twin["swing_tangential"][i]), 3),
                                                              abs=6e-4)
        time.sleep(0.5)
        after = pixels(canvas.screenshot())
        spectrum_drawn(page, shown["freq_tangential"])
        assert changed_pixels(before, after) > 200, "moving the slider did not move the machine"
        assert shown["time"] != at_start["time"]
        page.get_by_role("button", name="play").click()
        played = wait_for(page, lambda v: v.get("time", 0) > shown["time"] + 0.5, what="playback")
        page.get_by_role("button", name="pause").click()
        # Paused: the time shown comes to rest (updates already sent may still be drawn).
        deadline, paused, previous = time.monotonic() + 10.0, None, None
        while time.monotonic() < deadline:
            time.sleep(0.5)
            paused, previous = readout(page)["time"], paused
            if paused == previous:
                break
        assert paused == previous and paused >= played["time"], (paused, previous)
        page.close()
    finally:
        stop(view)


