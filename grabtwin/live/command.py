"""``grabtwin live``: the command over grabtwin.live.runtime.run_live."""

from __future__ import annotations

import signal
import threading
from pathlib import Path


def register(sub) -> None:
    from grabtwin.cli_args import add_replay_arguments
    from grabtwin.cli_args import positive_float as _positive_float
    from grabtwin.live.protocol import parse_address

    p = sub.add_parser(
        "live", help="run the twin beside the machine, fed its live UDP stream",
        description="Receive the machine's samples over UDP (spec/live-stream.md), simulate up to each "
                    "accepted sample's machine time, publish results and record everything to DIR "
                    "(input.parquet, twin.parquet, timing.parquet, summary.json). Prints "
                    "'listening on udp://HOST:PORT' when ready; stops on SIGINT/SIGTERM or at --duration.")
    p.add_argument("datasheet", help="machine datasheet (TOML)")
    p.add_argument("--listen", type=parse_address, required=True, metavar="HOST:PORT",
                   help="address to receive samples on (port 0: any free port, printed)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="recording directory")
    p.add_argument("--publish", type=parse_address, default=None, metavar="HOST:PORT",
                   help="subscriber to send results to (default: none)")
    p.add_argument("--publish-rate", type=_positive_float, default=10.0, metavar="HZ",
                   help="results per second of wall time (default 10)")
    p.add_argument("--stale-after", type=_positive_float, default=0.5, metavar="S",
                   help="wall seconds without an accepted sample before the twin reports stale (default 0.5)")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="S",
                   help="stop after this many wall seconds (default: run until SIGINT/SIGTERM)")
    add_replay_arguments(p)
    p.set_defaults(func=cmd_live)


def cmd_live(args) -> int:
    from grabtwin.cli_args import replay_options
    from grabtwin.io.datasheet import load_datasheet as _load_datasheet
    from grabtwin.live.runtime import LiveOptions, run_live

    ds = _load_datasheet(args.datasheet)
    options = LiveOptions(
        listen=args.listen, out_dir=args.out, publish=args.publish, publish_rate_hz=args.publish_rate,
        stale_after_s=args.stale_after, duration_s=args.duration, twin=replay_options(args),
    )
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        def ready(address):
            print(f"listening on udp://{address[0]}:{address[1]}", flush=True)

        summary = run_live(ds, options, stop=stop, ready=ready)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    d = summary.as_dict()
    print(f"stopped: {d['accepted']} accepted, {d['malformed']} malformed, {d['duplicate']} duplicate, "
          f"{d['lost']} lost; lateness p99 {d['lateness_p99_s'] * 1e3:.2f} ms, {d['overruns']} overruns; "
          f"recording in {args.out}", flush=True)
    return 0
