"""The live stream contract (docs/spec/live-stream.md): rule 1 parsing, the
four rules in order with their counters, result encoding."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from grabtwin.io.machine_log import LOG_COLUMNS, REQUIRED_COLUMNS, read_log
from grabtwin.live.protocol import (
    MAX_DATAGRAM_BYTES,
    OPTIONAL_COLUMNS,
    BadAddress,
    MalformedDatagram,
    ResultTooLarge,
    StreamGate,
    encode_result,
    encode_sample,
    parse_address,
    parse_datagram,
)
from grabtwin.live.stream import MALFORMED_KINDS, _malformed_payload, hostile_datagrams

SAMPLE = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.csv"
GOOD = {"time": 1.5, "slew_angle": 0.25, "luff_angle": 1.1, "cable_length": 5.0}


def counts(accepted: int = 0, malformed: int = 0, duplicate: int = 0, lost: int = 0) -> dict[str, int]:
    return {"accepted": accepted, "malformed": malformed, "duplicate": duplicate, "lost": lost}


def datagram(seq=0, **fields) -> bytes:
    return json.dumps({"seq": seq, **GOOD, **fields}).encode()


def sample_stream(seqs, times=None) -> list[bytes]:
    times = seqs if times is None else times
    return [datagram(s, time=float(t)) for s, t in zip(seqs, times)]


# --- rule 1 ------------------------------------------------------------------

def test_the_column_table_is_the_machine_logs():
    assert set(REQUIRED_COLUMNS) | set(OPTIONAL_COLUMNS) == set(LOG_COLUMNS)
    assert not set(REQUIRED_COLUMNS) & set(OPTIONAL_COLUMNS)


def test_a_good_datagram_parses_to_si_values():
    s = parse_datagram(datagram(7, slew_rate=0.5, p_slew_a=None, cable_rate=0, note="ignored", extra=[1, 2]))
    assert (s.seq, s.time, s.lost_before, s.invalid) == (7, 1.5, 0, ())
    assert set(s.values) == {*REQUIRED_COLUMNS, "slew_rate", "p_slew_a", "cable_rate"}
    assert s.values["slew_rate"] == 0.5 and type(s.values["cable_rate"]) is float
    assert math.isnan(s.values["p_slew_a"])  # null is a dropout


def test_integer_required_values_become_floats():
    s = parse_datagram(b'{"seq":1,"time":2,"slew_angle":0,"luff_angle":1,"cable_length":5}')
    assert all(type(v) is float for v in s.values.values()) and s.time == 2.0


@pytest.mark.parametrize("value", ["NaN", "12", True, [1.0], {"v": 1}, "<1e999>"])
def test_an_optional_value_that_is_no_number_is_a_dropout(value):
    raw = json.dumps({"seq": 3, **GOOD, "p_slew_a": value, "slew_rate": 0.1}).encode()
    raw = raw.replace(b'"<1e999>"', b"1e999")
    s = parse_datagram(raw)
    assert math.isnan(s.values["p_slew_a"]) and s.invalid == ("p_slew_a",) and s.values["slew_rate"] == 0.1
    gate = StreamGate()
    assert gate.offer(raw) is not None and gate.invalid_optional == 1 and gate.counts()["accepted"] == 1


def test_seq_accepts_an_integral_number():
    assert parse_datagram(datagram(7.0)).seq == 7
    assert parse_datagram(datagram(2**63 - 1)).seq == 2**63 - 1


def test_exactly_the_size_limit_is_accepted():
    base = datagram(1, pad="")
    raw = datagram(1, pad="x" * (MAX_DATAGRAM_BYTES - len(base)))
    assert len(raw) == MAX_DATAGRAM_BYTES and parse_datagram(raw).seq == 1
    with pytest.raises(MalformedDatagram, match="1401 bytes"):
        parse_datagram(datagram(1, pad="x" * (MAX_DATAGRAM_BYTES - len(base) + 1)))


def without(key: str) -> bytes:
    obj = {"seq": 1, **GOOD}
    del obj[key]
    return json.dumps(obj).encode()


MALFORMED = {
    "not utf-8": (b'{"seq":1,"time":1.0,"note":"\xff"}', "not UTF-8"),
    "utf-16": ('{"seq":1}'.encode("utf-16"), "not UTF-8"),
    "not json": (b"hello", "not JSON"),
    "truncated": (datagram(1)[:-3], "not JSON"),
    "array": (b"[1, 2, 3]", "not a JSON object"),
    "number": (b"42", "not a JSON object"),
    "null": (b"null", "not a JSON object"),
    "NaN token": (datagram(1).replace(b"0.25", b"NaN"), "not JSON"),
    "NaN token optional": (datagram(1, p_slew_a=1.0).replace(b"1.0}", b"NaN}"), "not JSON"),
    "Infinity token": (datagram(1).replace(b"5.0", b"-Infinity"), "not JSON"),
    "overflow": (datagram(1).replace(b"5.0", b"1e999"), "cable_length inf is not a finite number"),
    "huge int": (datagram(1).replace(b"5.0", b"1" + b"0" * 400), "cable_length 1000.* is not a finite number"),
    "NaN string": (datagram(1, luff_angle="NaN"), "luff_angle 'NaN' is not a number"),
    "required null": (datagram(1, time=None), "time None is not a number"),
    "required bool": (datagram(1, slew_angle=True), "slew_angle True is not a number"),
    "seq bool": (datagram(True), "seq True is not an integer"),
    "seq fraction": (datagram(1.5), "seq 1.5 is not an integer"),
    "seq negative": (datagram(-1), "seq -1 is not an integer"),
    "seq string": (datagram("1"), "seq '1' is not an integer"),
    "seq null": (datagram(None), "seq None is not an integer"),
    "seq beyond int64": (datagram(2**63), "seq 9223372036854775808 is not an integer"),
    **{f"missing {k}": (without(k), f"required key '{k}' missing") for k in ("seq", *REQUIRED_COLUMNS)},
}


@pytest.mark.parametrize("name", MALFORMED)
def test_rule_1_malformed(name):
    raw, reason = MALFORMED[name]
    with pytest.raises(MalformedDatagram, match=reason):
        parse_datagram(raw)
    gate = StreamGate()
    assert gate.offer(raw) is None and gate.counts() == counts(malformed=1)


# --- rules 2 to 4, in order --------------------------------------------------

def feed(gate: StreamGate, datagrams) -> list:
    return [gate.offer(d) for d in datagrams]


def test_a_clean_stream_is_all_accepted():
    gate = StreamGate()
    out = feed(gate, sample_stream(range(5)))
    assert [s.seq for s in out] == [0, 1, 2, 3, 4] and all(s.lost_before == 0 for s in out)
    assert gate.counts() == counts(accepted=5)


def test_the_first_sample_has_no_jump():
    gate = StreamGate()
    first = gate.offer(datagram(1000, time=1.0))
    assert first.lost_before == 0 and gate.counts() == counts(accepted=1)


def test_rule_2_duplicate_comes_before_the_time_rule():
    gate = StreamGate()
    feed(gate, sample_stream([0, 1]))
    assert gate.offer(datagram(1, time=1.0)) is None             # same seq, same time: rule 2
    assert gate.offer(datagram(0, time=99.0)) is None            # older seq, later time: rule 2
    assert gate.offer(datagram(1, time=-5.0)) is None            # same seq, time back: rule 2, not 3
    assert gate.counts() == counts(accepted=2, duplicate=3)


@pytest.mark.parametrize("t", [1.0, 0.5, -1.0])
def test_rule_3_time_not_after_the_last_accepted_is_malformed(t):
    gate = StreamGate()
    feed(gate, sample_stream([0, 1]))
    assert gate.offer(datagram(2, time=t)) is None
    assert gate.counts() == counts(accepted=2, malformed=1)
    assert gate.last_seq == 1 and gate.last_time == 1.0   # a dropped datagram changes no state


def test_rule_4_a_jump_counts_the_samples_in_between_as_lost():
    gate = StreamGate()
    out = feed(gate, sample_stream([0, 1, 5, 6]))
    assert [s.lost_before for s in out] == [0, 0, 3, 0]
    assert gate.counts() == counts(accepted=4, lost=3)


def test_a_skipped_sample_arriving_late_is_lost_and_then_a_duplicate():
    # 0, 2, 1: the jump to 2 counts 1 as lost; 1 then arrives not above 2.
    gate = StreamGate()
    out = feed(gate, sample_stream([0, 2, 1, 3], [0, 2, 1, 3]))
    assert out[2] is None and [s.seq for s in out if s] == [0, 2, 3]
    assert gate.counts() == counts(accepted=3, duplicate=1, lost=1)


def test_a_rejected_time_leaves_its_seq_lost():
    # Sample 1 breaks rule 3, so the jump 0 -> 2 counts it lost as well.
    gate = StreamGate()
    feed(gate, sample_stream([0, 1, 2], [5.0, 4.0, 6.0]))
    assert gate.counts() == counts(accepted=2, malformed=1, lost=1)


def test_malformed_datagrams_do_not_stop_the_stream():
    gate = StreamGate()
    out = feed(gate, [datagram(0, time=0.0), b"\x00garbage", b"{}", datagram(1, time=1.0)])
    assert [s.seq for s in out if s] == [0, 1]
    assert gate.counts() == counts(accepted=2, malformed=2)


# --- hostile streams: constructed counts == the gate's counts ------------------

@pytest.fixture(scope="module")
def sample_log():
    return read_log(SAMPLE)


@pytest.mark.parametrize("seed,fractions", [
    (0, {}),
    (1, dict(malformed=0.1, duplicate=0.05, reorder=0.05, lost=0.05, silence_at_s=20.0, silence_s=3.0)),
    (2, dict(malformed=0.0, duplicate=0.0, reorder=0.2, lost=0.0)),
    (3, dict(malformed=0.3, duplicate=0.1, reorder=0.1, lost=0.1, silence_at_s=78.0, silence_s=10.0)),
])
def test_stream_gate_reproduces_the_constructed_counts(sample_log, seed, fractions):
    datagrams, expected = hostile_datagrams(sample_log, seed=seed, **fractions)
    gate = StreamGate()
    accepted = [s for s in feed(gate, [d for _, d in datagrams]) if s is not None]
    assert gate.counts() == expected.counts()
    assert tuple(s.seq for s in accepted) == expected.accepted_seqs
    assert sum(s.lost_before for s in accepted) == expected.lost
    assert sum(expected.malformed_kinds.values()) == expected.malformed
    offsets = [t for t, _ in datagrams]
    assert offsets == sorted(offsets)
    if fractions.get("silence_s"):
        start, end = expected.silence
        assert not any(start <= t < end for t in offsets)


def test_hostile_streams_are_deterministic(sample_log):
    a = hostile_datagrams(sample_log, seed=5, reorder=0.02, lost=0.02)
    assert a == hostile_datagrams(sample_log, seed=5, reorder=0.02, lost=0.02)
    assert a[0] != hostile_datagrams(sample_log, seed=6, reorder=0.02, lost=0.02)[0]


def test_hostile_counts_for_a_known_construction(sample_log):
    n = sample_log.n_samples
    _, e = hostile_datagrams(sample_log, seed=0, malformed=0.01, duplicate=0.01, reorder=0.01, lost=0.01)
    k = round(0.01 * n)
    # Each swap: the early one accepted, the late one a duplicate, its seq lost.
    # Every malformed, lost and swapped-late seq is below the last accepted one
    # unless it is the very last sample.
    assert (e.malformed, e.duplicate) == (k, 2 * k)
    assert e.accepted == n - 3 * k  # the malformed, lost and late ones are not accepted
    assert e.lost in (3 * k, 3 * k - 1)


RULE_OF_KIND = {
    "garbage": "not UTF-8", "truncated": "not JSON", "not_object": "not a JSON object",
    "missing_key": "required key", "nan_string": "is not a number", "nan_token": "not JSON",
    "overflow": "is not a finite number", "bad_seq": "seq .* is not an integer",
    "oversize": "over the 1400-byte limit", "time_back": r"^time .* not after",
}


@pytest.mark.parametrize("kind", MALFORMED_KINDS)
def test_each_malformed_kind_breaks_its_rule(sample_log, kind):
    rng = np.random.default_rng(0)
    names = [c for c in LOG_COLUMNS if sample_log.has(c)]
    row = {c: float(sample_log[c][10]) for c in names}
    for _ in range(20):
        gate = StreamGate()
        gate.offer(encode_sample(0, {c: float(sample_log[c][0]) for c in names}))
        assert gate.offer(_malformed_payload(kind, 10, row, rng, float(sample_log.time[0]) - 0.01)) is None
        assert gate.last_verdict == "malformed" and re.search(RULE_OF_KIND[kind], gate.last_reason), gate.last_reason


# --- encoding ------------------------------------------------------------------

def test_encode_result_writes_nan_and_inf_as_null():
    raw = encode_result({"seq": 3, "status": "ok", "grab_x": float("nan"), "freq_radial": np.float64(np.inf),
                         "lateness_p99": np.float32(0.25), "accepted": np.int64(5), "vector": np.array([1.0, np.nan])})
    obj = json.loads(raw.decode("utf-8"), parse_constant=lambda c: pytest.fail(f"{c} in a result"))
    assert obj == {"seq": 3, "status": "ok", "grab_x": None, "freq_radial": None, "lateness_p99": 0.25,
                   "accepted": 5, "vector": [1.0, None]}


def test_encode_result_refuses_more_than_the_limit():
    overhead = len(encode_result({"note": ""}))
    assert len(encode_result({"note": "x" * (MAX_DATAGRAM_BYTES - overhead)})) == MAX_DATAGRAM_BYTES
    with pytest.raises(ResultTooLarge, match="1401 bytes"):
        encode_result({"note": "x" * (MAX_DATAGRAM_BYTES - overhead + 1)})
    with pytest.raises(ResultTooLarge):
        encode_result({"note": "é" * 700})  # counted in UTF-8 bytes, not characters


def test_encoded_samples_parse_back_exactly(sample_log):
    names = [c for c in LOG_COLUMNS if sample_log.has(c)]
    gate = StreamGate()
    for k in range(0, sample_log.n_samples, 97):
        values = {c: float(sample_log[c][k]) for c in names}
        s = gate.offer(encode_sample(k, values))
        assert s.seq == k and s.values == values


# --- addresses -------------------------------------------------------------------

def test_parse_address():
    assert parse_address("127.0.0.1:5005") == ("127.0.0.1", 5005)
    assert parse_address("0.0.0.0:0") == ("0.0.0.0", 0)  # listening on any free port
    assert parse_address("[::1]:9") == ("::1", 9)
    assert parse_address("machine.local:65535") == ("machine.local", 65535)
    for text, problem in [("127.0.0.1", "not HOST:PORT"), (":80", "not HOST:PORT"), ("::1:80", "in brackets"),
                          ("h:x", "port 'x' is not an integer"), ("h:65536", "outside 0 ... 65535"),
                          ("h:-1", "outside")]:
        with pytest.raises(BadAddress, match=re.escape(repr(text)) + ".*" + problem):
            parse_address(text)


def test_parse_address_as_an_argparse_type(capsys):
    import argparse

    parser = argparse.ArgumentParser(prog="x")
    parser.add_argument("--listen", type=parse_address)
    assert parser.parse_args(["--listen", "127.0.0.1:0"]).listen == ("127.0.0.1", 0)
    with pytest.raises(SystemExit):
        parser.parse_args(["--listen", "127.0.0.1"])
    assert "argument --listen: '127.0.0.1': not HOST:PORT" in capsys.readouterr().err
