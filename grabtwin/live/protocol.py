"""The UDP stream contract (docs/spec/live-stream.md): machine -> twin samples
and their four rules, twin -> subscriber results.

Parsing runs at up to 1 kHz beside a real-time simulation, so it is one
json decode and a few type checks, no validation framework.

Decisions the spec leaves open (each cites its words):

- ``seq`` is "integer >= 0": a JSON integer, or a number with no fractional
  part (JSON has one number type; 7.0 is the integer 7). Booleans, 1.5,
  negatives, and integers beyond int64 (they could not be recorded) are not.
- A JSON ``NaN``/``Infinity`` token makes the datagram "not a JSON object"
  (JSON has no such tokens): malformed, wherever it stands. A literal that
  overflows to infinity (1e999) is "not a finite number".
- A listed optional key whose value is neither a finite number nor null
  (a string, a bool, an object, 1e999): rule 1 makes a datagram malformed
  only for "a required key missing, or a required value that is not a finite
  number", so the sample is not malformed. Its type is "number or `null`" and
  "`null` is a dropout": a value that is neither carries no measurement, so
  it is recorded as a dropout too (NaN), and the key is named in
  `Sample.invalid` (`StreamGate.invalid_optional` counts such samples).
- Receive with a buffer larger than the limit (RECV_BUFFER_BYTES) so that an
  oversized datagram is seen whole and rejected rather than truncated into
  something that might parse.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from typing import Any, Mapping

from grabtwin.io.machine_log import LOG_COLUMNS, REQUIRED_COLUMNS

MAX_DATAGRAM_BYTES = 1400
RECV_BUFFER_BYTES = 65536
# Largest seq: it is recorded in an int64 column.
MAX_SEQ = 2**63 - 1
# A float seq is taken only while every integer is exact in a double.
_MAX_FLOAT_SEQ = 2.0**53

SAMPLE_REQUIRED_KEYS: tuple[str, ...] = ("seq", *REQUIRED_COLUMNS)
OPTIONAL_COLUMNS: tuple[str, ...] = tuple(c for c in LOG_COLUMNS if c not in REQUIRED_COLUMNS)
_OPTIONAL = frozenset(OPTIONAL_COLUMNS)
_NAN = float("nan")
_MISSING = object()

# StreamGate.last_verdict values.
ACCEPTED = "accepted"
MALFORMED = "malformed"
DUPLICATE = "duplicate"
# The spec's counters, in its order (StreamGate.counts() keys).
COUNTER_NAMES: tuple[str, ...] = ("accepted", "malformed", "duplicate", "lost")


class BadAddress(ValueError, argparse.ArgumentTypeError):
    """A HOST:PORT that does not name a UDP address (argparse shows its message)."""


class MalformedDatagram(ValueError):
    """A datagram breaks rule 1 (the message says how)."""


class ResultTooLarge(ValueError):
    """An encoded datagram would exceed MAX_DATAGRAM_BYTES."""


@dataclass(frozen=True, slots=True)
class Sample:
    """An accepted machine sample.

    values: every machine-log column the datagram carried (`time` and the
    required ones included), SI, NaN for a dropout. lost_before: samples
    skipped by the seq jump to this one (0 for the first accepted sample).
    invalid: optional keys whose value was neither a number nor null.
    """

    seq: int
    time: float
    values: dict[str, float]
    lost_before: int = 0
    invalid: tuple[str, ...] = ()


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not JSON")


_decode = json.JSONDecoder(parse_constant=_reject_constant).decode


def _parse(data: bytes) -> tuple[int, float, dict[str, float], tuple[str, ...]]:
    """Rule 1: (seq, time, values, invalid optional keys) or MalformedDatagram."""
    if len(data) > MAX_DATAGRAM_BYTES:
        raise MalformedDatagram(f"{len(data)} bytes, over the {MAX_DATAGRAM_BYTES}-byte limit")
    try:
        obj = _decode(bytes(data).decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise MalformedDatagram(f"not UTF-8 (byte {exc.start})") from None
    except (ValueError, RecursionError) as exc:
        raise MalformedDatagram(f"not JSON ({exc})") from None
    if type(obj) is not dict:
        raise MalformedDatagram(f"not a JSON object (a {type(obj).__name__})")
    seq = obj.get("seq", _MISSING)
    kind = type(seq)
    if kind is int:
        if not 0 <= seq <= MAX_SEQ:
            raise MalformedDatagram(f"seq {seq} is not an integer in 0 ... {MAX_SEQ}")
    elif kind is float and 0.0 <= seq <= _MAX_FLOAT_SEQ and seq.is_integer():
        seq = int(seq)
    elif seq is _MISSING:
        raise MalformedDatagram("required key 'seq' missing")
    else:
        raise MalformedDatagram(f"seq {seq!r} is not an integer >= 0")
    values: dict[str, float] = {}
    for key in REQUIRED_COLUMNS:
        value = obj.get(key, _MISSING)
        kind = type(value)
        if kind is int:
            try:
                value = float(value)
            except OverflowError:
                raise MalformedDatagram(f"{key} {value} is not a finite number") from None
        elif kind is not float:
            if value is _MISSING:
                raise MalformedDatagram(f"required key {key!r} missing")
            raise MalformedDatagram(f"{key} {value!r} is not a number")
        if not math.isfinite(value):
            raise MalformedDatagram(f"{key} {value!r} is not a finite number")
        values[key] = value
    invalid: tuple[str, ...] = ()
    if len(obj) > len(SAMPLE_REQUIRED_KEYS):
        for key, value in obj.items():
            if key not in _OPTIONAL:
                continue  # a required key (done) or one the spec does not list (ignored)
            kind = type(value)
            if kind is float:
                if not math.isfinite(value):
                    value, invalid = _NAN, (*invalid, key)
            elif value is None:
                value = _NAN
            elif kind is int:
                try:
                    value = float(value)
                except OverflowError:
                    value, invalid = _NAN, (*invalid, key)
            else:
                value, invalid = _NAN, (*invalid, key)
            values[key] = value
    return seq, values["time"], values, invalid


def parse_datagram(data: bytes) -> Sample:
    """Rule 1 alone (no stream state): the sample, or MalformedDatagram."""
    seq, time, values, invalid = _parse(data)
    return Sample(seq, time, values, 0, invalid)


class StreamGate:
    """The spec's four rules, in its order, over a stream of datagrams.

    offer() returns the accepted Sample or None for a dropped datagram (never
    raises for what a datagram holds); the counters follow the spec:
    malformed counts rules 1 and 3, duplicate rule 2, lost the seqs skipped
    by accepted jumps (a skipped seq that arrives later is then a duplicate).
    """

    __slots__ = ("accepted", "malformed", "duplicate", "lost", "invalid_optional",
                 "last_seq", "last_time", "last_verdict", "last_reason")

    def __init__(self) -> None:
        self.accepted = 0
        self.malformed = 0
        self.duplicate = 0
        self.lost = 0
        self.invalid_optional = 0
        self.last_seq: int | None = None
        self.last_time: float | None = None
        self.last_verdict: str | None = None
        self.last_reason: str = ""

    def counts(self) -> dict[str, int]:
        """The spec's counters since start, named as in its results."""
        return {name: getattr(self, name) for name in COUNTER_NAMES}

    def offer(self, data: bytes) -> Sample | None:
        try:
            seq, time, values, invalid = _parse(data)
        except MalformedDatagram as exc:
            self.malformed += 1
            self.last_verdict, self.last_reason = MALFORMED, str(exc)
            return None
        last = self.last_seq
        if last is not None:
            if seq <= last:
                self.duplicate += 1
                self.last_verdict, self.last_reason = DUPLICATE, f"seq {seq} not above {last}"
                return None
            if not time > self.last_time:
                self.malformed += 1
                self.last_verdict, self.last_reason = MALFORMED, f"time {time!r} not after {self.last_time!r}"
                return None
            lost = seq - last - 1
        else:
            lost = 0  # no jump before the first accepted sample: the twin may start late
        self.lost += lost
        self.accepted += 1
        if invalid:
            self.invalid_optional += 1
        self.last_seq, self.last_time = seq, time
        self.last_verdict, self.last_reason = ACCEPTED, ""
        return Sample(seq, time, values, lost, invalid)


def parse_address(text: str) -> tuple[str, int]:
    """HOST:PORT (IPv6 as [HOST]:PORT) -> (host, port), port 0 ... 65535 (0:
    any free port, for listening). Syntax only: no name lookup. BadAddress
    names the text and the problem."""
    host, sep, port_text = text.rpartition(":")
    bracketed = host.startswith("[") and host.endswith("]")
    if bracketed:
        host = host[1:-1]
    if not sep or not host or any(c in host for c in "[]/ ") or (":" in host and not bracketed):
        raise BadAddress(f"{text!r}: not HOST:PORT (an IPv6 host goes in brackets: [::1]:PORT)")
    try:
        port = int(port_text)
    except ValueError:
        raise BadAddress(f"{text!r}: port {port_text!r} is not an integer") from None
    if not 0 <= port <= 65535:
        raise BadAddress(f"{text!r}: port {port} outside 0 ... 65535")
    return host, port


# ---------------------------------------------------------------------------
# Encoding (results, and samples for the machine side)

def json_safe(value: Any) -> Any:
    """`value` with every non-finite float as None and numpy scalars and
    arrays as Python numbers and lists (strict JSON has no NaN)."""
    if type(value) is float:
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return json_safe(value.tolist())  # numpy scalar or array
    if isinstance(value, float):  # a float subclass
        return float(value) if math.isfinite(value) else None
    return value


def _encode(fields: Mapping[str, Any], what: str) -> bytes:
    payload = json.dumps(json_safe(fields), ensure_ascii=False, allow_nan=False,
                         separators=(",", ":")).encode("utf-8")
    if len(payload) > MAX_DATAGRAM_BYTES:
        raise ResultTooLarge(f"{what} of {len(payload)} bytes exceeds the {MAX_DATAGRAM_BYTES}-byte "
                             f"datagram limit (keys: {', '.join(fields)})")
    return payload


def encode_result(fields: Mapping[str, Any]) -> bytes:
    """One twin -> subscriber result: a JSON object, UTF-8, NaN/inf as null.
    ResultTooLarge beyond MAX_DATAGRAM_BYTES (never truncated)."""
    return _encode(fields, "result")


def encode_sample(seq: int, values: Mapping[str, float]) -> bytes:
    """One machine -> twin sample: `seq` then `values` (SI machine-log
    columns, `time` among them), NaN as null (a dropout)."""
    return _encode({"seq": seq, **values}, "sample")
