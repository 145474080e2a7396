"""Fuzzing the input readers: whatever the bytes, only the project's own
errors escape (LogError, DatasheetError, FmuMappingError), with its one
documented warning (LogDropoutWarning); never another exception type, which
the command line would show as a failed run instead of bad input.

Each test draws structured inputs near the contract (valid files with one
thing changed, headers and cells from the edge cases, big integers, values
at the float limits) and raw or mutated bytes. Bounded for CI: derandomized
(the same examples every run), no example database, and max_examples and a
deadline per test such that the whole file runs in well under 30 s.

Fixed in the readers with this file (the last two tests pin them): TOML
nested too deeply (RecursionError) or with an integer of more than 4300
digits (a bare ValueError without the file name), in the datasheet and the
mapping reader; a mapping integer beyond the float range (OverflowError in
math.isfinite) and a scale that overflows with its unit. The random
examples (also 3000 per test, fresh seeds) found nothing further.
"""

from __future__ import annotations

import io
import math
import os
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grabtwin.fmu_bridge.errors import FmuMappingError
from grabtwin.fmu_bridge.mapping import builtin_mapping_path, load_mapping
from grabtwin.io.datasheet import ABSENT_MEANS_NONE, PLAUSIBLE_BOUNDS, DatasheetError, load_datasheet
from grabtwin.io.machine_log import LogDropoutWarning, LogError, read_log
from grabtwin.io.units import COLUMN_QUANTITY, PRESSURE_COLUMNS, UNIT_FACTORS

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_DS = ROOT / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"
SAMPLE_LOG = ROOT / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.csv"
MAPPING = builtin_mapping_path("slew_drive")

# GRABTWIN_FUZZ_EXAMPLES=N fuzzes longer, with fresh random examples each run
# (what found the crashes fixed with this file); CI runs the fixed default.
_EXPLORE = os.environ.get("GRABTWIN_FUZZ_EXAMPLES")
FUZZ = settings(max_examples=int(_EXPLORE or 250), deadline=2000, derandomize=_EXPLORE is None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def expect_only(errors, call):
    """Run `call` with every warning an error except the documented ones;
    return its result, or None when it raised one of `errors`."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", LogDropoutWarning)
        try:
            return call()
        except errors as exc:
            assert str(exc).strip(), f"{type(exc).__name__} without a message"
            return None


def mutate(data: bytes, draw) -> bytes:
    """A few random byte edits (flip, insert, delete, duplicate a slice)."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        if not out:
            out += draw(st.binary(min_size=1, max_size=8))
            continue
        i = draw(st.integers(0, len(out) - 1))
        op = draw(st.sampled_from(["flip", "insert", "delete", "dup"]))
        if op == "flip":
            out[i] = draw(st.integers(0, 255))
        elif op == "insert":
            out[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del out[i:i + draw(st.integers(1, 16))]
        else:
            j = min(len(out), i + draw(st.integers(1, 32)))
            out[i:i] = out[i:j]
    return bytes(out)


# --- machine log: CSV -------------------------------------------------------

UNITS = ["", "[s]", "[ms]", "[deg]", "[rad]", "[m]", "[mm]", "[bar]", "[MPa]", "[%]", "[1]", "[]", "[ ]",
         "[deg/s]", "[x]", "[", "]", "[[m]]"]
NAMES = [*COLUMN_QUANTITY, "note", "epoch", "", " ", "time ", "#x", "slew_angle", "a,b"]
CELLS = ["0", "1", "-1", "0.5", "1e308", "-1e308", "1.7976931348623157e308", "1e309", "5e-324", "nan",
         "inf", "-inf", "", " ", "x", "1_0", "١", "0x10", '"1"', '"a,b"', "1e", "+", "--1", "100", "101",
         "9007199254740993", "1" + "0" * 400, "\t2", "2\r"]


def unit_for(name: str, draw) -> str:
    """Mostly a unit that fits the column (so that the rows get read), else any."""
    quantity = COLUMN_QUANTITY.get(name)
    if quantity is not None and draw(st.integers(0, 4)) != 0:
        return draw(st.sampled_from(["", *(f"[{u}]" for u in UNIT_FACTORS[quantity])]))
    return draw(st.sampled_from(UNITS))


@st.composite
def csv_logs(draw) -> bytes:
    kind = draw(st.sampled_from(["structured", "structured", "structured", "mutated", "raw"]))
    if kind == "raw":
        return draw(st.binary(max_size=300) | st.text(max_size=300).map(lambda t: t.encode("utf-8", "surrogatepass")))
    if kind == "mutated":
        head = SAMPLE_LOG.read_bytes()[:1500]
        return mutate(head[: head.rfind(b"\n") + 1], draw)
    names = ["time", "slew_angle", "luff_angle", "cable_length"]
    names += draw(st.lists(st.sampled_from(NAMES), max_size=4))
    names = draw(st.permutations(names)) if draw(st.booleans()) else names
    header = [n + unit_for(n, draw) for n in names]
    n_rows = draw(st.integers(0, 8))
    step = draw(st.sampled_from([0.01, 1e-3, 1e6, 1e300, 0.0]))
    rows = []
    for r in range(n_rows):
        row = [repr(r * step)] + ["1.0"] * (len(names) - 1)
        for _ in range(draw(st.sampled_from([0, 0, 0, 1, 2]))):
            row[draw(st.integers(0, len(row) - 1))] = draw(st.sampled_from(CELLS) | st.text(max_size=5))
        if draw(st.integers(0, 19)) == 0:
            row = row[:-1]
        rows.append(row)
    comments = draw(st.lists(st.sampled_from(["# rec", "#", "# ä"]), max_size=2))
    newline = draw(st.sampled_from(["\n", "\n", "\n", "\r\n", "\r"]))
    text = newline.join(comments + [",".join(header)] + [",".join(r) for r in rows]) + newline
    prefix = draw(st.sampled_from(["", "\ufeff"]))
    return (prefix + text).encode("utf-8", errors="surrogatepass")


def check_log(log) -> None:
    """What a log that loaded promises: SI values, finite, time increasing."""
    assert log.n_samples >= 2
    t = log.time
    assert np.isfinite(t).all() and (np.diff(t) > 0).all()
    for name, values in log.columns.items():
        if name in COLUMN_QUANTITY:
            finite = np.isfinite(values)
            if name in PRESSURE_COLUMNS:
                assert (finite | np.isnan(values)).all() and np.isnan(values).sum() == len(log.dropouts[name])
            else:
                assert finite.all(), name


@FUZZ
@given(data=csv_logs())
def test_csv_log_reader_raises_only_log_errors(scratch, data):
    path = scratch / "fuzz.csv"
    path.write_bytes(data)
    log = expect_only(LogError, lambda: read_log(path))
    if log is not None:
        check_log(log)


# --- machine log: Parquet -----------------------------------------------------

def _int_values(n, draw, low, high):
    special = [v for v in (2**53, 2**53 + 1, -(2**53) - 1, 2**63 - 1, low, high) if low <= v <= high]
    return draw(st.lists(st.one_of(st.none(), st.integers(low, high), st.sampled_from(special)),
                         min_size=n, max_size=n))


@st.composite
def parquet_columns(draw, n: int):
    kind = draw(st.sampled_from(["float64", "float32", "int64", "uint64", "int8", "string", "bool",
                                 "null", "timestamp", "dictionary", "list", "decimal", "struct", "binary",
                                 "duration"]))
    if kind in ("float64", "float32"):
        values = draw(st.lists(st.none() | st.floats(allow_nan=True, allow_infinity=True, width=64 if kind == "float64" else 32)
                               | st.sampled_from([0.01, 1.0, 1e308]), min_size=n, max_size=n))
        return pa.array(values, type=pa.float64() if kind == "float64" else pa.float32())
    if kind == "int64":
        return pa.array(_int_values(n, draw, -2**63, 2**63 - 1), type=pa.int64())
    if kind == "uint64":
        return pa.array(_int_values(n, draw, 0, 2**64 - 1), type=pa.uint64())
    if kind == "int8":
        return pa.array(_int_values(n, draw, -128, 127), type=pa.int8())
    if kind == "string":
        return pa.array(draw(st.lists(st.none() | st.sampled_from(CELLS) | st.text(max_size=4), min_size=n, max_size=n)))
    if kind == "bool":
        return pa.array(draw(st.lists(st.none() | st.booleans(), min_size=n, max_size=n)))
    if kind == "null":
        return pa.nulls(n)
    if kind == "timestamp":
        return pa.array(list(range(n)), type=pa.timestamp("ms"))
    if kind == "dictionary":
        return pa.array(["1.0", "x"] * n)[:n].dictionary_encode()
    if kind == "list":
        return pa.array([[1.0, 2.0]] * n)
    if kind == "struct":
        return pa.array([{"a": 1.0}] * n, type=pa.struct([("a", pa.float64())]))
    if kind == "binary":
        return pa.array([b"1.0"] * n)
    if kind == "duration":
        return pa.array(list(range(n)), type=pa.duration("ms"))
    import decimal

    return pa.array([decimal.Decimal("1.5")] * n, type=pa.decimal128(5, 2))


@st.composite
def parquet_tables(draw) -> pa.Table:
    n = draw(st.integers(0, 6))
    names = ["time", "slew_angle", "luff_angle", "cable_length"]
    names += draw(st.lists(st.sampled_from(NAMES), max_size=3, unique=True))
    names = [nm + unit_for(nm, draw) for nm in names]
    columns = {}
    for name in names:
        if name.startswith("time") and draw(st.integers(0, 3)) != 0:
            columns[name] = pa.array([0.01 * i for i in range(n)])
        elif draw(st.integers(0, 2)) != 0:
            columns[name] = pa.array([1.0] * n)
        else:
            columns[name] = draw(parquet_columns(n))
    table = pa.table(columns)
    if draw(st.booleans()):
        table = table.replace_schema_metadata({b"grabtwin.comments": draw(st.sampled_from(
            [b'["a"]', b"[", b"{}", b"[1]", b'"x"', b"\xff"]))})
    return table


def table_bytes(table: pa.Table) -> bytes:
    buffer = io.BytesIO()
    pq.write_table(table, buffer)
    return buffer.getvalue()


@FUZZ
@given(table=parquet_tables(), how=st.sampled_from(["as written", "mutated", "raw", "dataset"]), data=st.data())
def test_parquet_log_reader_raises_only_log_errors(scratch, table, how, data):
    path = scratch / "fuzz.parquet"
    if path.is_dir():
        for part in path.iterdir():
            part.unlink()
        path.rmdir()
    elif path.exists():
        path.unlink()
    if how == "dataset":
        path.mkdir()
        (path / "part-0.parquet").write_bytes(table_bytes(table))
        other = data.draw(parquet_tables())
        (path / "part-1.parquet").write_bytes(table_bytes(other))
    elif how == "raw":
        path.write_bytes(data.draw(st.binary(max_size=300)))
    elif how == "mutated":
        path.write_bytes(mutate(table_bytes(table), data.draw))
    else:
        path.write_bytes(table_bytes(table))
    log = expect_only(LogError, lambda: read_log(path))
    if log is not None:
        check_log(log)


# --- datasheet ------------------------------------------------------------------

ODD_VALUES = st.one_of(
    st.integers(), st.sampled_from([10**309, -(10**309), 2**53 + 1, 0, -1, 1, 16, 17]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e308, 5e-324, -0.0, 1e-9, 1e9]),
    st.booleans(), st.text(max_size=6), st.lists(st.integers(), max_size=2),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@st.composite
def datasheets(draw) -> bytes:
    kind = draw(st.sampled_from(["structured", "structured", "mutated", "raw"]))
    if kind == "raw":
        return draw(st.binary(max_size=200))
    if kind == "mutated":
        return mutate(SAMPLE_DS.read_bytes(), draw)
    mapping = tomllib.loads(SAMPLE_DS.read_text(encoding="utf-8"))
    keys = [(s, k) for s in mapping for k in mapping[s]]
    for _ in range(draw(st.integers(1, 4))):
        section, key = draw(st.sampled_from(keys))
        op = draw(st.sampled_from(["value", "value", "bound", "delete", "extra", "section"]))
        if not isinstance(mapping[section], dict):
            continue
        if op == "value":
            mapping[section][key] = draw(ODD_VALUES)
        elif op == "bound":  # just inside or outside a plausibility bound
            low, high, _ = PLAUSIBLE_BOUNDS[section][key]
            end = draw(st.sampled_from([low, high]))
            mapping[section][key] = draw(st.sampled_from([end, math.nextafter(end, math.inf),
                                                          math.nextafter(end, -math.inf), int(end)]))
        elif op == "delete":
            mapping[section].pop(key, None)
        elif op == "extra":
            mapping[section][draw(st.text(min_size=1, max_size=5))] = draw(ODD_VALUES)
        else:
            mapping[section] = draw(ODD_VALUES)
    return tomli_w.dumps(mapping).encode("utf-8")


@FUZZ
@given(data=datasheets())
def test_datasheet_reader_raises_only_datasheet_errors(scratch, data):
    path = scratch / "fuzz.toml"
    path.write_bytes(data)
    ds = expect_only(DatasheetError, lambda: load_datasheet(path))
    if ds is not None:
        for section, keys in PLAUSIBLE_BOUNDS.items():
            for key, (low, high, _) in keys.items():
                value = getattr(getattr(ds, section), key)
                if value is None:  # an optional key whose absence is its meaning (a rigid boom, a sliding ring)
                    assert (section, key) in ABSENT_MEANS_NONE
                    continue
                assert low <= (len(value) if isinstance(value, str) else value) <= high, (section, key)


def test_datasheet_reader_survives_deep_nesting_and_huge_integers(scratch):
    for text in ["x = " + "[" * 50_000 + "]" * 50_000, "x = " + "{a = " * 5_000 + "1" + "}" * 5_000,
                 SAMPLE_DS.read_text(encoding="utf-8").replace("mass_kg = 11500.0", "mass_kg = " + "9" * 5000)]:
        path = scratch / "deep.toml"
        path.write_text(text, encoding="utf-8")
        with pytest.raises(DatasheetError, match="deep.toml: invalid TOML"):
            load_datasheet(path)


# --- FMU mapping file -------------------------------------------------------------

@st.composite
def mappings(draw) -> bytes:
    kind = draw(st.sampled_from(["structured", "structured", "mutated", "raw"]))
    if kind == "raw":
        return draw(st.binary(max_size=200))
    if kind == "mutated":
        return mutate(MAPPING.read_bytes(), draw)
    mapping = tomllib.loads(MAPPING.read_text(encoding="utf-8"))
    tables = [("fmu",), ("inputs", "valve"), ("inputs", "rate"), ("outputs", "effort"),
              ("outputs", "pressures", "p_slew_a"), ("parameters", "motors"), ("parameters", "p_a_start")]
    for _ in range(draw(st.integers(1, 4))):
        where = draw(st.sampled_from(tables))
        table = mapping
        for part in where[:-1]:
            table = table.setdefault(part, {}) if isinstance(table, dict) else {}
        if not isinstance(table, dict):
            continue
        op = draw(st.sampled_from(["replace", "field", "field", "delete"]))
        if op == "replace":
            table[where[-1]] = draw(ODD_VALUES)
        elif op == "delete":
            table.pop(where[-1], None)
        else:
            entry = table.get(where[-1])
            if isinstance(entry, dict):
                field = draw(st.sampled_from(["variable", "unit", "sign", "key", "twin", "value", "scale",
                                              "path", "builtin", "x"]))
                entry[field] = draw(ODD_VALUES | st.sampled_from(["bar", "deg", "N.m", "kN", "%", "slew_drive",
                                                                  "a.b", "slew_drive.x_deg", "absent.fmu"]))
    return tomli_w.dumps(mapping).encode("utf-8")


@FUZZ
@given(data=mappings())
def test_mapping_reader_raises_only_mapping_errors(scratch, data):
    path = scratch / "fuzz-mapping.toml"
    path.write_bytes(data)
    expect_only(FmuMappingError, lambda: load_mapping(path))


def test_mapping_reader_survives_deep_nesting_and_huge_integers(scratch):
    text = MAPPING.read_text(encoding="utf-8")
    for bad in ["x = " + "[" * 50_000 + "]" * 50_000,
                text.replace('motors = { key = "slew_drive.motors" }', "motors = " + "9" * 400),
                text.replace('motors = { key = "slew_drive.motors" }', "motors = " + "9" * 5000),
                text.replace('gear_ratio = { key = "slew_drive.gear_ratio" }',
                             'gear_ratio = { key = "slew_drive.gear_ratio", scale = 1' + "0" * 400 + " }"),
                text.replace('gear_ratio = { key = "slew_drive.gear_ratio" }',
                             'gear_ratio = { key = "slew_drive.gear_ratio", unit = "ms", scale = 1e308 }')]:
        path = scratch / "deep-mapping.toml"
        path.write_text(bad, encoding="utf-8")
        with pytest.raises(FmuMappingError, match="deep-mapping.toml: "):
            load_mapping(path)


def test_cli_refuses_a_mapping_with_a_huge_integer_with_one_line(tmp_path, capsys):
    # Through `simulate`: before, math.isfinite(10**400) was an OverflowError.
    from grabtwin.cli import main
    from grabtwin.io.machine_log import write_log

    mapping = tmp_path / "huge.toml"
    mapping.write_text(MAPPING.read_text(encoding="utf-8").replace(
        'motors = { key = "slew_drive.motors" }', "motors = 1" + "0" * 400), encoding="utf-8")
    log = tmp_path / "short.csv"
    write_log(log, {"time": 0.01 * np.arange(5), "slew_angle": np.zeros(5), "luff_angle": np.full(5, 1.1),
                    "cable_length": np.full(5, 5.0)})
    rc = main(["simulate", str(SAMPLE_DS), str(log), "--out", str(tmp_path / "sim.csv"), "--hydraulics", "slew",
               "--slew-mapping", str(mapping), "--backend", "mujoco"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{mapping}: [parameters] motors.value: must be a finite number, got an integer of 401 digits" in err
