"""``grabtwin live``: the command over grabtwin.live.runtime.run_live (and,
with --realtime / --cpu, grabtwin.live.priority applied before it starts)."""

from __future__ import annotations

import argparse
import threading
from pathlib import Path


def _priority(text: str) -> int:
    """argparse type of --realtime: a SCHED_FIFO priority (1-99)."""
    from grabtwin.live.priority import priority_range

    low, high = priority_range()
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a priority: {text!r} (an integer {low}-{high}; the datasheet goes before --realtime)") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"the priority must be {low}-{high} (got {text})")
    return value


def _cpu(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a core number: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (got {text})")
    return value


def register(sub) -> None:
    from grabtwin.cli_args import add_replay_arguments
    from grabtwin.cli_args import positive_float as _positive_float
    from grabtwin.live.priority import DEFAULT_PRIORITY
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
    p.add_argument("--realtime", type=_priority, nargs="?", const=DEFAULT_PRIORITY, default=None,
                   metavar="PRIORITY",
                   help=f"run the thread that steps the twin under SCHED_FIFO at PRIORITY (1-99, default "
                        f"{DEFAULT_PRIORITY}; "
                        "the threads it starts run at normal priority) and lock the process's memory "
                        "(mlockall, on fault), as onboard. It yields its core between samples: the loop "
                        "sleeps in the socket's receive whenever no datagram waits; a twin that cannot keep up "
                        "runs its core flat out until it has caught up. Needs root, CAP_SYS_NICE or "
                        "RLIMIT_RTPRIO (and CAP_IPC_LOCK or RLIMIT_MEMLOCK); not permitted: exit 2")
    p.add_argument("--cpu", type=_cpu, default=None, metavar="N",
                   help="pin the thread that steps the twin, and those it starts, to core N (the threads "
                        "already there stay free)")
    p.add_argument("--damping", type=Path, default=None, metavar="FILE",
                   help="a damping file (grabtwin tune's DIR/damping.toml): run the swing damping controller on "
                        "the streamed samples and publish its slew valve command as valve_slew_command "
                        "(the samples need the operator's valve_slew)")
    p.add_argument("--commission", type=Path, action="append", default=[], metavar="LOG",
                   help="a commissioning log of this machine (repeatable): the soft sensor takes its swing "
                        "length per plane from it (grabtwin.assist.sensor_commissioning), as grabtwin estimate "
                        "--commission does")
    add_replay_arguments(p)
    p.set_defaults(func=cmd_live)


def cmd_live(args) -> int:
    from grabtwin.cli_args import replay_options, stop_on_signals
    from grabtwin.io.datasheet import load_datasheet as _load_datasheet
    from grabtwin.live.runtime import LiveOptions, run_live

    ds = _load_datasheet(args.datasheet)
    options = LiveOptions(
        listen=args.listen, out_dir=args.out, publish=args.publish, publish_rate_hz=args.publish_rate,
        stale_after_s=args.stale_after, duration_s=args.duration, twin=replay_options(args), damping=args.damping,
        commission=tuple(args.commission),
    )
    # In this thread (run_live's loop runs in it: it steps the twin), before
    # the runtime starts, so the threads it starts are pinned with it and
    # run at normal priority (grabtwin.live.priority).
    if getattr(args, "cpu", None) is not None:
        from grabtwin.live.priority import pin_thread

        pin_thread(args.cpu)
    if getattr(args, "realtime", None) is not None:
        from grabtwin.live.priority import apply_realtime

        apply_realtime(args.realtime)
    with stop_on_signals(threading.Event()) as stop:
        def ready(address):
            print(f"listening on udp://{address[0]}:{address[1]}", flush=True)

        summary = run_live(ds, options, stop=stop, ready=ready)
    d = summary.as_dict()
    print(f"stopped: {d['accepted']} accepted, {d['malformed']} malformed, {d['duplicate']} duplicate, "
          f"{d['lost']} lost; lateness p99 {d['lateness_p99_s'] * 1e3:.2f} ms, {d['overruns']} overruns; "
          f"recording in {args.out}", flush=True)
    return 0
