"""``grabtwin view`` in the browser: update rate, sample-to-screen latency,
and the live twin's lateness with the view attached and without.

    python benchmarks/view_latency.py [--seconds 30] [--repeats 3] [--publish-rate 20] [--speed 1]
                                      [--priority 50] [--control]

Each repeat makes two runs of ``grabtwin live --realtime PRIORITY`` (SCHED_FIFO,
as onboard; ``--priority 0``: without --realtime, at normal priority) fed the
bundled sample by ``grabtwin stream``'s player (in this process, at ×--speed,
looped) for --seconds of wall time, the twin pinned to core 0 and everything
else (this process, the view, chromium, at their normal priority) to core 1,
as the live benchmark pins it:

- without the view: the twin publishes to a port nobody listens on (it
  sends the same datagrams either way);
- with the view: ``grabtwin view udp://...`` listens there and headless
  chromium (playwright, WebGL on SwiftShader) shows the page.

In the browser a MutationObserver on the readout notes each new machine
time shown, stamped with Date.now() at the next animation frame (the frame
that paints it). Sample-to-screen latency: that stamp minus the wall time
the player sent the sample of that machine time (the last one at or before
it; both clocks are this machine's CLOCK_REALTIME). Update rate: distinct
times shown per second. Twin lateness: the p99 of summary.json (every sample
after the twin's start-up) and the steady-state p99, from timing.parquet,
of the samples arriving after the first WARMUP_S (3 s, as the browser's
figures skip); "within 10 %" is judged on the steady state, where a run's
one-off transients (a start-up that took a little longer, the page's first
results) do not decide it; beside it, each run's overruns (the share of
steady-state samples later than the interval to the next). Where the
browser's time goes: the frames the 3D canvas draws (WebGL draw calls, per
animation frame) and the CPU of chromium's GPU process (SwiftShader), its
renderer and the view over the same seconds (/proc). The figures are
medians over the repeats; the runs of a repeat are back to back. Check the
machine's load (`uptime`) before and after: other work on either core
shows in every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "grabtwin" / "data" / "sample"
DATASHEET = SAMPLES / "sample-01-slew90-L05.toml"
LOG = SAMPLES / "sample-01-slew90-L05.csv"
CLI = [sys.executable, "-m", "grabtwin.cli"]
# As onboard: the twin has a core of its own (core 0); the player, the view and
# the browser share the other (this process and its children: core 1).
TWIN_CORE = ["taskset", "-c", "0"] if shutil.which("taskset") and os.cpu_count() >= 2 else []
# The first seconds of a run are left out of the browser's figures and of the
# steady-state lateness: the twin is built at the first sample, the page gets
# its first results.
WARMUP_S = 3.0

OBSERVER = """
() => {
  window.__shown = [];
  const seen = new Set();
  // textContent of the changed nodes only: innerText would lay the page out at every mutation.
  const look = (records) => {
    for (const r of records) {
      const text = (r.target.nodeType === 3 ? r.target.parentNode : r.target).textContent || "";
      const m = text.match(/\\bt (-?[0-9.]+) s/);
      if (!m || seen.has(m[1])) continue;
      seen.add(m[1]);
      const t = parseFloat(m[1]);
      requestAnimationFrame(() => window.__shown.push([Date.now(), t]));
    }
  };
  new MutationObserver(look).observe(document.body, {subtree: true, childList: true, characterData: true});
}
"""


# Before the page's own scripts: count the frames the 3D canvas draws (a WebGL
# draw call in an animation frame after the previous frame's).
GL_FRAMES = """
window.__glFrames = 0;
let drawn = false;
for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
  for (const fn of ["drawElements", "drawArrays", "drawElementsInstanced", "drawArraysInstanced"]) {
    const orig = C.prototype[fn];
    if (orig) C.prototype[fn] = function (...a) { drawn = true; return orig.apply(this, a); };
  }
}
const tick = () => { if (drawn) { window.__glFrames++; drawn = false; } requestAnimationFrame(tick); };
requestAnimationFrame(tick);
"""


def descendants(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def cpu_seconds(pids) -> dict[str, float]:
    """CPU seconds so far of the browser's GPU process, its renderers and the view, by kind."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for pid in pids:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        kind = ("gpu" if "--type=gpu-process" in cmd else "renderer" if "--type=renderer" in cmd
                else "view" if "grabtwin.cli view" in cmd else None)
        if kind:
            out[kind] = out.get(kind, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc) -> None:
    if proc is not None and proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def one_run(browser, seconds: float, speed: float, publish_rate: float, with_view: bool, busy: bool = False,
            priority: int = 50) -> dict:
    from grabtwin.io.machine_log import read_log
    from grabtwin.live.stream import stream_log

    udp = free_udp_port()
    view = page = hog = None
    out = Path(tempfile.mkdtemp(prefix="view-bench-")) / "rec"
    try:
        if busy:  # the control: core 1 kept busy by a loop that is not the view
            hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        if with_view:
            view = subprocess.Popen([*CLI, "view", f"udp://127.0.0.1:{udp}", "--datasheet", str(DATASHEET),
                                     "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            url = view.stdout.readline().split()[1]
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.add_init_script(GL_FRAMES)
            page.goto(url)
            page.wait_for_selector("canvas", timeout=30_000)
            page.evaluate(OBSERVER)
        realtime = ["--realtime", str(priority)] if priority else []
        live = subprocess.Popen([*TWIN_CORE, *CLI, "live", str(DATASHEET), "--listen", "127.0.0.1:0", "--out", str(out),
                                 "--publish", f"127.0.0.1:{udp}", "--publish-rate", str(publish_rate), *realtime],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = live.stdout.readline()
        if not line.startswith("listening on"):
            live.wait()
            raise SystemExit(f"grabtwin live did not start: {live.stderr.read().strip()}")
        port = int(line.strip().rsplit(":", 1)[1])
        sent_wall: list[float] = []
        sent_time: list[float] = []

        def on_sent(_scheduled, _sent, payload):
            sent_wall.append(time.time())
            sent_time.append(json.loads(payload)["time"])

        halt = threading.Event()
        player = threading.Thread(target=stream_log, args=(read_log(LOG), ("127.0.0.1", port)),
                                  kwargs={"speed": speed, "loop": True, "stop_event": halt, "on_sent": on_sent},
                                  daemon=True)
        player.start()
        time.sleep(min(WARMUP_S, seconds / 2))  # as below: the first seconds are left out
        cpu0, frames0, wall0 = cpu_seconds(descendants(os.getpid())), 0, time.monotonic()
        if page is not None:
            frames0 = page.evaluate("window.__glFrames")
        time.sleep(seconds - min(WARMUP_S, seconds / 2))
        cpu1, wall1 = cpu_seconds(descendants(os.getpid())), time.monotonic()
        shown = page.evaluate("window.__shown") if page is not None else []
        frames = (page.evaluate("window.__glFrames") - frames0) if page is not None else 0
        halt.set()
        player.join()
        stop(live)
        summary = json.loads((out / "summary.json").read_text())
        timing = pq.read_table(out / "timing.parquet", columns=["time", "arrival_s", "lateness_s"]).to_pydict()
    finally:
        if page is not None:
            page.close()
        stop(view)
        if hog is not None:
            hog.kill()
            hog.wait()
    arrival, late = np.array(timing["arrival_s"]), np.array(timing["lateness_s"])
    steady = arrival > arrival[0] + WARMUP_S
    # An overrun: later than the machine-time interval to the next sample (the last has none).
    overrun = late[:-1] > np.diff(timing["time"])
    result = {"lateness_p99_ms": summary["lateness_p99_s"] * 1e3,
              "steady_p99_ms": float(np.percentile(late[steady], 99)) * 1e3,
              "steady_overruns_pct": float(np.mean(overrun[steady[:-1]])) * 100,
              "overruns": summary["overruns"], "startup_ms": summary["startup_s"] * 1e3,
              "accepted": summary["accepted"]}
    if with_view:
        # Skip the first seconds (the twin is built at the first sample; the page's first results).
        shown = [(w / 1e3, t) for w, t in shown]
        st, sw = np.array(sent_time), np.array(sent_wall)
        start = sw[0] + WARMUP_S
        shown = [(w, t) for w, t in shown if w > start]
        lat = []
        for wall, t in shown:
            i = int(np.searchsorted(st, t + 2.5e-3, side="right")) - 1  # the twin's time is on its 2 ms grid
            if i >= 0:
                lat.append((wall - sw[i]) * 1e3)
        span = shown[-1][0] - shown[0][0] if len(shown) > 1 else float("nan")
        busy = {k: (cpu1.get(k, 0.0) - cpu0.get(k, 0.0)) / (wall1 - wall0) for k in ("gpu", "renderer", "view")}
        result.update({
            "gl_frames_per_s": frames / (wall1 - wall0),
            "gpu_cores": busy["gpu"], "renderer_cores": busy["renderer"], "view_cores": busy["view"],
            "gpu_ms_per_gl_frame": busy["gpu"] * (wall1 - wall0) / max(frames, 1) * 1e3,
            "updates_per_s": (len(shown) - 1) / span if span > 0 else float("nan"),
            "latency_ms_p50": float(np.percentile(lat, 50)), "latency_ms_p95": float(np.percentile(lat, 95)),
            "latency_ms_max": float(np.max(lat)),
        })
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--publish-rate", type=float, default=20.0)
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--control", action="store_true",
                        help="a third run per repeat: no view, core 1 kept busy by a bare loop (what a busy "
                             "core beside the twin costs it, whatever keeps it busy)")
    parser.add_argument("--priority", type=int, default=50,
                        help="the twin's SCHED_FIFO priority (grabtwin live --realtime PRIORITY; default 50); "
                             "0: without --realtime, at normal priority")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    from grabtwin.view.browser import launch

    if TWIN_CORE:
        os.sched_setaffinity(0, {1})  # the browser, the view and the player it starts: core 1

    modes = ("without", "with", "busy") if args.control else ("without", "with")
    runs = {mode: [] for mode in modes}
    with sync_playwright() as p:
        browser = launch(p)
        for k in range(args.repeats):
            for mode in modes:
                r = one_run(browser, args.seconds, args.speed, args.publish_rate, mode == "with", mode == "busy",
                            priority=args.priority)
                runs[mode].append(r)
                print(f"repeat {k + 1} {mode:7s} view: " + ", ".join(f"{n} {v:.2f}" for n, v in r.items()),
                      flush=True)
        browser.close()

    def med(mode, key):
        return statistics.median(r[key] for r in runs[mode])

    p99_without, p99_with = med("without", "lateness_p99_ms"), med("with", "lateness_p99_ms")
    steady_without, steady_with = med("without", "steady_p99_ms"), med("with", "steady_p99_ms")
    twin = f"--realtime {args.priority}" if args.priority else "normal priority"
    print(f"\nmedian of {args.repeats} ({args.seconds:g} s each, publish {args.publish_rate:g} Hz, "
          f"stream x{args.speed:g}, twin {twin}):")
    print(f"  view updates            {med('with', 'updates_per_s'):.1f} /s")
    print(f"  sample-to-screen        p50 {med('with', 'latency_ms_p50'):.0f} ms, "
          f"p95 {med('with', 'latency_ms_p95'):.0f} ms, max {med('with', 'latency_ms_max'):.0f} ms")
    print(f"  3D canvas frames        {med('with', 'gl_frames_per_s'):.1f} /s, GPU process (SwiftShader) "
          f"{med('with', 'gpu_ms_per_gl_frame'):.0f} ms of CPU per frame")
    print(f"  CPU, of a core          GPU process {med('with', 'gpu_cores'):.2f}, renderer "
          f"{med('with', 'renderer_cores'):.2f}, view {med('with', 'view_cores'):.2f}")

    def each(key, fmt="{:.2f}"):
        return "; ".join(f"{m} " + ", ".join(fmt.format(r[key]) for r in runs[m]) for m in modes)

    print(f"  twin lateness p99, steady state (after {WARMUP_S:g} s, timing.parquet): without view "
          f"{steady_without:.2f} ms, with view {steady_with:.2f} ms: ratio {steady_with / steady_without:.3f} "
          f"({(steady_with / steady_without - 1) * 100:+.1f} %; "
          f"within 10 %: {'yes' if steady_with <= 1.1 * steady_without else 'no'})")
    print(f"    each repeat, ms       {each('steady_p99_ms')}")
    print(f"  twin lateness p99, after start-up (summary.json): without view {p99_without:.2f} ms, with view "
          f"{p99_with:.2f} ms: ratio {p99_with / p99_without:.3f} ({(p99_with / p99_without - 1) * 100:+.1f} %)")
    print(f"    each repeat, ms       {each('lateness_p99_ms')}")
    print(f"  overruns, steady state  each repeat, % of samples: {each('steady_overruns_pct', '{:.3f}')}")
    print(f"  overruns, after start-up (summary.json), each repeat: {each('overruns', '{:d}')}")
    print(f"  start-up (summary.json) each repeat, ms: {each('startup_ms', '{:.0f}')}")
    if args.control:
        print(f"  control: no view, core 1 busy: twin lateness p99, steady state {med('busy', 'steady_p99_ms'):.2f} "
              f"ms ({(med('busy', 'steady_p99_ms') / steady_without - 1) * 100:+.1f} %)")


if __name__ == "__main__":
    main()
