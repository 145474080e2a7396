"""``grabtwin stream LOG --to HOST:PORT``: a recorded log played over UDP as
the machine would send it (the machine side of docs/spec/live-stream.md),
and hostile streams for testing a receiver.

Exit status as grabtwin.cli: 0 the log was sent (or SIGINT/SIGTERM stopped
it), 1 sending failed, 2 bad input (one line naming the file or option).
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Iterator

import numpy as np

from grabtwin.io.machine_log import LOG_COLUMNS, REQUIRED_COLUMNS, MachineLog
from grabtwin.io.units import RATE_COLUMN
from grabtwin.live.protocol import COUNTER_NAMES, BadAddress, encode_sample, json_safe, parse_address

# on_sent(scheduled_s, sent_s, payload): both seconds since the stream started
# (perf_counter), the schedule already divided by the speed.
OnSent = Callable[[float, float, bytes], None]


@dataclass(frozen=True)
class StreamReport:
    sent: int
    passes: int          # complete passes through the log
    wall_s: float
    max_behind_s: float  # the largest delay of a send behind its schedule
    stopped: bool        # ended by stop_event (SIGINT/SIGTERM) rather than the end


def resolve_address(text: str) -> tuple[int, tuple]:
    """A destination HOST:PORT (IPv6 as [HOST]:PORT, port 1 ... 65535) ->
    (address family, socket address); BadAddress names `--to TEXT`."""
    try:
        host, port = parse_address(text)
    except BadAddress as exc:
        raise BadAddress(f"--to {exc}") from None
    if port == 0:
        raise BadAddress(f"--to {text!r}: port 0 is no destination (1 ... 65535)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise BadAddress(f"--to {text!r}: cannot resolve host {host!r} ({exc})") from None
    family, _, _, _, sockaddr = infos[0]
    return family, sockaddr


def _as_destination(address: str | tuple[str, int]) -> tuple[int, tuple]:
    if isinstance(address, str):
        return resolve_address(address)
    host, port = address
    return resolve_address(f"[{host}]:{port}" if ":" in host else f"{host}:{port}")


def play(schedule: Iterable[tuple[float, bytes]], address: str | tuple[str, int], *,
         stop_event: threading.Event | None = None, on_sent: OnSent | None = None) -> StreamReport:
    """Send each payload at its offset (seconds, nondecreasing) after the
    start on the wall clock. Each send time is start + offset, so waiting
    never accumulates drift; a send that is already late goes at once, none
    is skipped. The report's `passes` is 0 (the callers know what a pass is)."""
    family, sockaddr = _as_destination(address)
    stop = stop_event if stop_event is not None else threading.Event()
    sent = 0
    behind = 0.0
    stopped = False
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        start = time.perf_counter()
        for offset_s, payload in schedule:
            target = start + offset_s
            # A wait may return a little early; the loop makes a send never early.
            while (delay := target - time.perf_counter()) > 0.0:
                if stop.wait(delay):
                    break
            if stop.is_set():
                stopped = True
                break
            try:
                sock.sendto(payload, sockaddr)
            except ConnectionRefusedError:
                pass  # nobody listening yet (an earlier ICMP): the machine keeps sending
            now = time.perf_counter()
            behind = max(behind, now - target)
            sent += 1
            if on_sent is not None:
                on_sent(offset_s, now - start, payload)
        wall = time.perf_counter() - start
    return StreamReport(sent, 0, wall, behind, stopped)


# Rates change sign when a log is played backwards.
_RATE_COLUMNS = frozenset(RATE_COLUMN.values())


def _log_rows(log: MachineLog) -> tuple[list[str], list[list[float]]]:
    """The log's machine-log columns (SI) and its rows; other columns are not sent."""
    names = [c for c in LOG_COLUMNS if log.has(c)]
    return names, [list(row) for row in zip(*(log[c].tolist() for c in names))]


def stream_log(log: MachineLog, address: str | tuple[str, int], *, speed: float = 1.0, loop: bool = False,
               stop_event: threading.Event | None = None, on_sent: OnSent | None = None) -> StreamReport:
    """Send one sample datagram per log row, sample k at start + (t_k - t_0)/speed.

    seq counts 0, 1, 2, ... across passes; with loop, pass r sends time
    t_k + r * (duration + one median sample period), so time keeps
    increasing, until stop_event is set. Every other pass plays the log
    backwards (the rates' signs turned): a machine that slewed to the dump
    slews back to the trench, where a jump from the log's end to its start
    would teleport the carriage, and no drive follows that.
    """
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed must be a finite number > 0 (got {speed!r})")
    names, rows = _log_rows(log)
    backwards_rows = [[-v if n in _RATE_COLUMNS else v for n, v in zip(names, row)] for row in reversed(rows)]
    times = log.time.tolist()
    t0 = times[0]
    pass_s = (times[-1] - t0) + log.sample_period_s
    done = [0]

    def schedule() -> Iterator[tuple[float, bytes]]:
        seq = 0
        offset = 0.0
        while True:
            for t, row in zip(times, rows if done[0] % 2 == 0 else backwards_rows):
                values = dict(zip(names, row))
                values["time"] = t + offset
                yield (t - t0 + offset) / speed, encode_sample(seq, values)
                seq += 1
            done[0] += 1
            if not loop:
                return
            offset = done[0] * pass_s  # a product, not a running sum: no drift over many passes

    report = play(schedule(), address, stop_event=stop_event, on_sent=on_sent)
    return replace(report, passes=done[0])


# ---------------------------------------------------------------------------
# Hostile streams

MALFORMED_KINDS: tuple[str, ...] = (
    "garbage",        # bytes that are not UTF-8
    "truncated",      # half a JSON object
    "not_object",     # a JSON array
    "missing_key",    # a required key left out
    "nan_string",     # a required value as the string "NaN"
    "nan_token",      # a required value as the JSON-invalid token NaN
    "overflow",       # a required value 1e999 (infinite)
    "bad_seq",        # seq true, fractional or negative
    "oversize",       # over 1400 bytes (an ignored key padded)
    "time_back",      # a valid seq with a time before the first sample (rule 3)
)


@dataclass(frozen=True)
class HostileExpectation:
    """What a receiver following the spec must count for a hostile stream,
    derived from how it was built (not by running the rules)."""

    accepted: int
    malformed: int
    duplicate: int
    lost: int
    accepted_seqs: tuple[int, ...]
    malformed_kinds: dict[str, int] = field(default_factory=dict)
    silence: tuple[float, float] | None = None   # [start, end) in seconds after the first sample

    def counts(self) -> dict[str, int]:
        """The counters in the form of StreamGate.counts()."""
        return {name: getattr(self, name) for name in COUNTER_NAMES}


def _malformed_payload(kind: str, seq: int, values: dict, rng: np.random.Generator, t_before: float) -> bytes:
    """Sample `seq` broken in the way `kind` names, and only that way (its
    dropouts stay nulls, so no stray NaN token makes it malformed twice)."""
    good = json_safe({"seq": seq, **values})
    victim = REQUIRED_COLUMNS[int(rng.integers(len(REQUIRED_COLUMNS)))]
    if kind == "garbage":
        return b"\xff" + rng.integers(0, 256, int(rng.integers(8, 200)), dtype=np.uint8).tobytes()
    if kind == "truncated":
        whole = json.dumps(good).encode()
        return whole[: len(whole) // 2]
    if kind == "not_object":
        return json.dumps(list(good.values())).encode()
    if kind == "missing_key":
        del good[("seq", *REQUIRED_COLUMNS)[int(rng.integers(len(REQUIRED_COLUMNS) + 1))]]
    elif kind == "nan_string":
        good[victim] = "NaN"
    elif kind == "nan_token":
        good[victim] = math.nan
        return json.dumps(good, allow_nan=True).encode()  # writes the bare token NaN
    elif kind == "overflow":
        good[victim] = "<overflow>"
        return json.dumps(good).encode().replace(b'"<overflow>"', b"1e999")
    elif kind == "bad_seq":
        good["seq"] = (True, seq + 0.5, -1 - seq)[int(rng.integers(3))]
    elif kind == "oversize":
        good["padding"] = "x" * 1400
    elif kind == "time_back":
        good["time"] = t_before
    else:
        raise ValueError(f"unknown malformed kind {kind!r}")
    return json.dumps(good).encode()


def hostile_datagrams(log: MachineLog, *, seed: int, malformed: float = 0.05, duplicate: float = 0.01,
                      reorder: float = 0.01, lost: float = 0.01, silence_at_s: float | None = None,
                      silence_s: float = 0.0) -> tuple[list[tuple[float, bytes]], HostileExpectation]:
    """A deterministic hostile stream from a log, and what a receiver must count.

    Each sample k (seq k) gets one fate; fractions are of the log's samples:
      malformed - its datagram corrupted (MALFORMED_KINDS, in turn at random);
      duplicate - sent twice in a row (the second is a duplicate);
      reorder   - a neighbour pair swapped: k arrives just after k+1 (k+1 is
                  accepted with k counted lost; k is then late: a duplicate);
      lost      - never sent (a seq gap);
      silence   - nothing sent while t - t_0 is in [silence_at_s, +silence_s):
                  those samples are lost too.
    Sample 0 is always sent intact, so rule 3 has a time to compare with.
    Send offsets are t_k - t_0 (the log's time; divide by a speed to play faster).

    Counts: every accepted seq arrives after all smaller accepted ones, so
    accepted = |A| for the set A of intact first arrivals, lost = the seqs
    between min(A) and max(A) not in A (a skipped seq that arrives later is
    still lost: it was counted when the jump was accepted), duplicate = the
    second copies plus the late halves of the swaps, malformed = the
    corrupted datagrams.
    """
    rng = np.random.default_rng(seed)
    names, rows = _log_rows(log)
    times = log.time.tolist()
    n = len(times)
    t0 = times[0]
    offsets = [t - t0 for t in times]
    silent = [False] * n
    silence = None
    if silence_at_s is not None and silence_s > 0.0:
        silence = (float(silence_at_s), float(silence_at_s) + float(silence_s))
        silent = [silence[0] <= o < silence[1] for o in offsets]
    fate = ["normal"] * n
    for k in range(n):
        if silent[k]:
            fate[k] = "silent"
    free = [k for k in range(1, n) if fate[k] == "normal"]

    def how_many(fraction: float, what: str) -> int:
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"{what} must be a fraction in 0 ... 1 (got {fraction!r})")
        return int(round(fraction * n))

    n_swap, n_bad = how_many(reorder, "reorder"), how_many(malformed, "malformed")
    n_dup, n_lost = how_many(duplicate, "duplicate"), how_many(lost, "lost")
    swaps = 0
    for k in rng.permutation(free).tolist():
        if swaps == n_swap:
            break
        if k + 1 < n and fate[k] == "normal" and fate[k + 1] == "normal":
            fate[k], fate[k + 1] = "late", "early"
            swaps += 1
    if swaps < n_swap:
        raise ValueError(f"cannot place {n_swap} swapped pairs in {n} samples")
    free = [k for k in free if fate[k] == "normal"]
    if n_bad + n_dup + n_lost > len(free):
        raise ValueError(f"{n_bad + n_dup + n_lost} malformed, duplicate and lost samples do not fit "
                         f"beside the {swaps} swaps in {n} samples")
    chosen = rng.permutation(free).tolist()
    for k in chosen[:n_bad]:
        fate[k] = "malformed"
    for k in chosen[n_bad:n_bad + n_dup]:
        fate[k] = "duplicate"
    for k in chosen[n_bad + n_dup:n_bad + n_dup + n_lost]:
        fate[k] = "lost"

    period = log.sample_period_s
    datagrams: list[tuple[float, bytes]] = []
    kinds: dict[str, int] = {}
    accepted: list[int] = []

    def sample(k: int) -> bytes:
        values = dict(zip(names, rows[k]))
        return encode_sample(k, values)

    for k in range(n):
        f = fate[k]
        if f in ("silent", "lost", "late"):
            continue  # "late" goes out after its neighbour, below
        if f == "malformed":
            kind = MALFORMED_KINDS[int(rng.integers(len(MALFORMED_KINDS)))]
            kinds[kind] = kinds.get(kind, 0) + 1
            datagrams.append((offsets[k], _malformed_payload(kind, k, dict(zip(names, rows[k])), rng,
                                                             t0 - period)))
            continue
        datagrams.append((offsets[k], sample(k)))
        accepted.append(k)
        if f == "duplicate":
            datagrams.append((offsets[k], sample(k)))
        elif f == "early":
            datagrams.append((offsets[k], sample(k - 1)))
    n_accepted = len(accepted)
    expectation = HostileExpectation(
        accepted=n_accepted,
        malformed=n_bad,
        duplicate=n_dup + swaps,
        lost=(accepted[-1] - accepted[0] + 1 - n_accepted) if accepted else 0,
        accepted_seqs=tuple(accepted),
        malformed_kinds=kinds,
        silence=silence,
    )
    return datagrams, expectation


def play_datagrams(datagrams: Iterable[tuple[float, bytes]], address: str | tuple[str, int], *,
                   speed: float = 1.0, stop_event: threading.Event | None = None,
                   on_sent: OnSent | None = None) -> StreamReport:
    """Play (offset_s, payload) pairs, e.g. hostile_datagrams(), on the wall clock."""
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed must be a finite number > 0 (got {speed!r})")
    report = play(((offset / speed, payload) for offset, payload in datagrams), address,
                  stop_event=stop_event, on_sent=on_sent)
    return replace(report, passes=0 if report.stopped else 1)


# ---------------------------------------------------------------------------
# Command line

def _speed(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text})")
    return value


def cmd_stream(args) -> int:
    from grabtwin.cli_args import EXIT_FAILED, BadInput, stop_on_signals
    from grabtwin.io.machine_log import read_log

    with stop_on_signals(threading.Event()) as stop:
        try:
            resolve_address(args.to)
        except BadAddress as exc:
            raise BadInput(str(exc)) from None
        log = read_log(args.log)
        try:
            report = stream_log(log, args.to, speed=args.speed, loop=args.loop, stop_event=stop)
        except OSError as exc:
            print(f"grabtwin stream: failed: sending to {args.to}: {exc}", file=sys.stderr)
            return EXIT_FAILED
    how = "stopped" if report.stopped else "done"
    print(f"{how}: sent {report.sent} samples of {args.log} to {args.to} in {report.wall_s:.2f} s "
          f"({report.passes} full pass{'es' * (report.passes != 1)}, speed {args.speed:g}, "
          f"at most {report.max_behind_s * 1e3:.1f} ms behind schedule)")
    return 0


def register(subparsers) -> None:
    """Add ``grabtwin stream`` to the ``grabtwin`` parser."""
    p = subparsers.add_parser(
        "stream", help="play a machine log over UDP as the machine would send it",
        description="Send a recorded machine log (CSV or Parquet) to HOST:PORT over UDP, one JSON sample "
                    "per datagram (docs/spec/live-stream.md), paced to the wall clock at the log's own "
                    "times divided by --speed. With --loop the log repeats, seq and time continuing, "
                    "until SIGINT or SIGTERM.")
    p.add_argument("log", help="machine log (CSV or Parquet)")
    p.add_argument("--to", required=True, metavar="HOST:PORT", help="the twin's UDP address (IPv6 as [HOST]:PORT)")
    p.add_argument("--speed", type=_speed, default=1.0, metavar="X",
                   help="playback speed, a multiple of real time (default 1)")
    p.add_argument("--loop", action="store_true",
                   help="repeat the log until interrupted, every other pass backwards (rates negated), so that "
                        "the machine never jumps from the log's end to its start")
    p.set_defaults(func=cmd_stream)


def main(argv: list[str] | None = None) -> int:
    """``grabtwin stream`` on its own (argv without the command name), with
    grabtwin.cli's exit codes and one-line errors."""
    from grabtwin.cli_args import EXIT_BAD_INPUT, BadInput
    from grabtwin.io.machine_log import LogError

    parser = argparse.ArgumentParser(prog="grabtwin")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["stream", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except (LogError, BadInput, ValueError) as exc:
        lines = str(exc).splitlines() or [type(exc).__name__]
        print(f"grabtwin stream: error: {lines[0]}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"grabtwin stream: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
