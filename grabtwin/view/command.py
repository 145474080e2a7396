"""``grabtwin view SOURCE``: the command over grabtwin.view.serve."""

from __future__ import annotations

import threading

EXAMPLE_SOURCES = "udp://HOST:PORT (what grabtwin live --publish sends to), a recording directory or a machine log"


def register(sub) -> None:
    from grabtwin.cli_args import add_replay_arguments, positive_float

    p = sub.add_parser(
        "view", help="a browser view of the twin: live, a recording, or a replayed log",
        description="Serve a browser view of SOURCE on http://HOST:PORT: the machine in 3D from the one URDF, "
                    "time traces, the spectrum of the last window with the swing frequency marked and the "
                    "runtime's health. SOURCE: " + EXAMPLE_SOURCES + " (replayed on the twin in the view's "
                    "process). Prints 'serving http://HOST:PORT' when the page is up; stops on SIGINT/SIGTERM.")
    p.add_argument("source", metavar="SOURCE", help=EXAMPLE_SOURCES)
    p.add_argument("--datasheet", default=None, metavar="FILE.toml",
                   help="the machine's datasheet (default for a log: the .toml beside it with its name)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve the page on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, metavar="P",
                   help="port to serve on (default 8080; 0: any free port; a port in use: the next free one); "
                        "the one taken is printed")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="X",
                   help="playback speed of a recording or log (default 1: real time)")
    add_replay_arguments(p)
    p.set_defaults(func=cmd_view)


def cmd_view(args) -> int:
    from grabtwin.cli_args import BadInput, replay_options, stop_on_signals
    from grabtwin.view.server import ViewOptions, serve
    from grabtwin.view.source import default_datasheet

    if not 0 <= args.port <= 65535:
        raise BadInput(f"--port {args.port}: outside 0 ... 65535")
    datasheet = args.datasheet
    if datasheet is None:
        if args.source.startswith("udp://") or default_datasheet(args.source) is None:
            raise BadInput(f"SOURCE {args.source}: --datasheet FILE.toml is needed (the machine the view shows; "
                           f"only a log with its NAME.toml beside it has a default)")
        datasheet = default_datasheet(args.source)
    options = replay_options(args)
    with stop_on_signals(threading.Event()) as stop:
        serve(args.source, datasheet=datasheet, options=ViewOptions(host=args.host, port=args.port, speed=args.speed),
              replay_options=options, stop=stop, ready=lambda url: print(f"serving {url}", flush=True))
    return 0
