"""Lateness and memory of ``grabtwin live`` fed a 100 Hz stream.

    python benchmarks/live_latency.py [--minutes 5] [--hydraulics none full] [--memory-speed 12]
                                      [--backend pybullet] [--view] [--realtime [PRIORITY]]

For each hydraulics mode: ``grabtwin live`` (its own process, pinned to one
core, as onboard) is fed the bundled 100 Hz sample looped by ``grabtwin
stream`` at real time (×1, pinned to the other core) for --minutes of wall
time; the figures are the runtime's own summary.json (lateness from the
datagram's arrival (the kernel's receive timestamp where Python exposes
SO_TIMESTAMPNS, the moment it is read otherwise) to the twin having
simulated up to its machine time; an overrun is lateness beyond the interval
to the next sample; the samples from the first one until the twin has caught
up with the stream after building itself are its start-up, reported apart)
and its resident memory (VmRSS) after the warm-up (60 s, or a fifth of a shorter
run: the first recording parts filled, the allocator's pools grown) and at
the end. Then
the memory run: one hour of machine time streamed at ×--memory-speed.
--view adds a subscriber receiving the published results (a viewer's load on
the twin: the publishing, not the drawing). --realtime runs the twin as
``grabtwin live --realtime PRIORITY`` (SCHED_FIFO, memory locked).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "grabtwin" / "data" / "sample"
CLI = [sys.executable, "-m", "grabtwin.cli"]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for {pid}")


def _pin(core: int):
    def pin():
        if hasattr(os, "sched_setaffinity") and core in os.sched_getaffinity(0):
            os.sched_setaffinity(0, {core})
    return pin


def _drain(sock: socket.socket, stop: threading.Event, seen: list) -> None:
    sock.settimeout(0.1)
    while not stop.is_set():
        try:
            seen.append(sock.recv(65536))
        except TimeoutError:
            pass


def run(name: str, hydraulics: str, backend: str, wall_s: float, speed: float, view: bool,
        realtime: int | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="grabtwin-live-bench-") as tmp:
        out = Path(tmp) / "rec"
        args = [*CLI, "live", str(SAMPLES / f"{name}.toml"), "--listen", "127.0.0.1:0", "--out", str(out),
                "--backend", backend, "--hydraulics", hydraulics, "--duration", f"{wall_s + 5:g}"]
        if realtime is not None:
            args += ["--realtime", str(realtime)]
        sub = stop = thread = None
        seen: list = []
        if view:
            sub = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sub.bind(("127.0.0.1", 0))
            args += ["--publish", f"127.0.0.1:{sub.getsockname()[1]}"]
            stop = threading.Event()
            thread = threading.Thread(target=_drain, args=(sub, stop, seen), daemon=True)
            thread.start()
        live = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_pin(0))
        port = int(live.stdout.readline().strip().rsplit(":", 1)[1])
        streamer = subprocess.Popen([*CLI, "stream", str(SAMPLES / f"{name}.csv"), "--to", f"127.0.0.1:{port}",
                                     "--speed", f"{speed:g}", "--loop"], stdout=subprocess.DEVNULL,
                                    preexec_fn=_pin(1))
        try:
            # Memory after the warm-up (the first recording parts filled, the
            # allocator's pools grown), then at the end.
            time.sleep(min(60.0, 0.2 * wall_s))
            rss_start = rss_mb(live.pid)
            time.sleep(max(wall_s - min(60.0, 0.2 * wall_s), 0.0))
            rss_end = rss_mb(live.pid)
        finally:
            streamer.terminate()
            streamer.wait()
        _, err = live.communicate(timeout=60)
        if live.returncode != 0:
            raise RuntimeError(f"grabtwin live exited {live.returncode}: {err.strip()}")
        if stop is not None:
            stop.set()
            thread.join()
            sub.close()
        summary = json.loads((out / "summary.json").read_text())
    return {**summary, "rss_start_mb": rss_start, "rss_end_mb": rss_end, "results_received": len(seen),
            "hydraulics": hydraulics, "speed": speed, "wall_s_streamed": wall_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", default="sample-01-slew90-L05")
    ap.add_argument("--backend", default="pybullet", choices=("pybullet", "mujoco"))
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--hydraulics", nargs="+", default=["none", "full"], choices=["none", "slew", "full"])
    ap.add_argument("--memory-speed", type=float, default=12.0, help="speed of the one-hour memory run (0: skip)")
    ap.add_argument("--view", action="store_true", help="a subscriber receives the published results")
    ap.add_argument("--realtime", type=int, nargs="?", const=50, default=None, metavar="PRIORITY",
                    help="the twin under SCHED_FIFO at PRIORITY (grabtwin live --realtime; default 50)")
    args = ap.parse_args()
    runs = [(h, args.minutes * 60.0, 1.0) for h in args.hydraulics]
    if args.memory_speed > 0:
        runs.append((args.hydraulics[0], 3600.0 / args.memory_speed, args.memory_speed))
    print(f"grabtwin live, {args.backend}, {args.log} looped at 100 Hz x speed, view={args.view}, "
          f"realtime={args.realtime}")
    print("| hydraulics | speed | wall [s] | accepted | lateness p50 [ms] | p99 [ms] | max [ms] | overruns "
          "| start-up [ms] (samples waiting, their max lateness [ms]) "
          "| RSS after warm-up [MB] | RSS at end [MB] | growth [MB] | simulated [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|", flush=True)
    rows = []
    for hydraulics, wall_s, speed in runs:  # each row as it is done: a long run's figures are not lost
        r = run(args.log, hydraulics, args.backend, wall_s, speed, args.view, args.realtime)
        rows.append(r)
        print(f"| {r['hydraulics']} | x{r['speed']:g} | {r['wall_s_streamed']:.0f} | {r['accepted']} "
              f"| {r['lateness_p50_s'] * 1e3:.3f} | {r['lateness_p99_s'] * 1e3:.3f} | {r['lateness_max_s'] * 1e3:.1f} "
              f"| {r['overruns']} | {r['startup_s'] * 1e3:.0f} ({r['startup_samples']}, "
              f"{r['startup_lateness_max_s'] * 1e3:.0f}) | {r['rss_start_mb']:.1f} | {r['rss_end_mb']:.1f} "
              f"| {r['rss_end_mb'] - r['rss_start_mb']:+.1f} | {r['simulated_s']:.0f} |", flush=True)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
