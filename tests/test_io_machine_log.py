"""Machine log reader/writer: every rule of spec/machine-log.md."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from grabtwin.io.machine_log import LogDropoutWarning, LogError, find_gaps, read_log, write_log

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
SAMPLES = sorted(SAMPLE_DIR.glob("*.csv"))
# Rows and duration from grabtwin/data/sample/README.md.
SAMPLE_ROWS = {"sample-01-slew90-L05.csv": 8001, "sample-02-slew90-L12.csv": 9001,
               "sample-03-luff-slew-L08.csv": 9001}

HEADER = ["time", "slew_angle", "luff_angle", "cable_length", "p_slew_a", "valve_slew"]


def good_rows(n: int = 10) -> list[list[str]]:
    return [[f"{0.01 * i:.2f}", f"{0.001 * i}", "1.1", "5.0", "1500000", "0.5"] for i in range(n)]


def write_csv(tmp_path: Path, header, rows, comments=("recorder test",), name="run.csv") -> Path:
    """Lines: the comments, then the header, then the rows (row r is on line
    len(comments) + 1 + r)."""
    lines = [f"# {c}" for c in comments] + [",".join(header)] + [",".join(r) for r in rows]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def log_error(path: Path, **kwargs) -> str:
    with pytest.raises(LogError) as info:
        read_log(path, **kwargs)
    message = str(info.value)
    assert message.startswith(str(path) + ":")
    return message


def set_cell(rows, row: int, column: str, value: str, header=HEADER):
    """row: 1-based data row."""
    rows[row - 1][header.index(column)] = value
    return rows


# --- positive -------------------------------------------------------------

@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_every_bundled_sample_loads(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the samples have no dropouts
        log = read_log(path)
    assert log.n_samples == SAMPLE_ROWS[path.name]
    # 100 Hz nominal (README); jitter is well below 1 % of the period.
    assert log.sample_period_s == pytest.approx(0.01, rel=1e-3)
    assert np.all(np.diff(log.time) > 0)
    # Luff angles in rad: the samples run between 62 and 68 deg.
    assert np.all((log["luff_angle"] > math.radians(60)) & (log["luff_angle"] < math.radians(70)))
    assert set(log.dropouts) == {"p_slew_a", "p_slew_b", "p_luff_piston", "p_luff_rod"}
    assert all(rows.size == 0 for rows in log.dropouts.values())
    assert all(unit == "" for unit in log.units.values())
    assert log.rate("slew_angle") is log["slew_rate"]


def test_dropouts_in_a_full_sample_are_located(tmp_path):
    # Empty cells force the text path (no np.loadtxt).
    lines = (SAMPLE_DIR / "sample-02-slew90-L12.csv").read_text(encoding="utf-8").split("\n")
    for k in (100, 2000, 8999):
        cells = lines[k].split(",")
        cells[7] = ""  # p_slew_a
        lines[k] = ",".join(cells)
    path = tmp_path / "drop.csv"
    path.write_text("\n".join(lines), encoding="utf-8")
    with pytest.warns(LogDropoutWarning):
        log = read_log(path)
    np.testing.assert_array_equal(log.dropouts["p_slew_a"], [99, 1999, 8998])


def test_quoted_fields_are_read_with_the_csv_rules(tmp_path):
    path = tmp_path / "q.csv"
    path.write_text('# c\n"time","slew_angle[deg]",luff_angle,cable_length,note\n'
                    '0.0,"1.5",1.1,5.0,"a, b"\n0.01,2.0,1.1,5.0,c\n0.02,x,1.1,5.0,d\n', encoding="utf-8")
    assert log_error(path) == f"{path}: column 'slew_angle' row 3 (line 5): non-numeric value 'x'"
    path.write_text(path.read_text(encoding="utf-8").replace(",x,", ",2.5,"), encoding="utf-8")
    log = read_log(path)
    np.testing.assert_allclose(log["slew_angle"], np.radians([1.5, 2.0, 2.5]), rtol=1e-15)
    assert list(log["note"]) == ["a, b", "c", "d"]


def test_comments_and_columns_are_read(tmp_path):
    path = write_csv(tmp_path, HEADER, good_rows(), comments=("recorder A", "operator B"))
    log = read_log(path)
    assert log.source == str(path)
    assert log.comments == ("recorder A", "operator B")
    assert list(log.columns) == HEADER and log.has("valve_slew") and not log.has("luff_rate")
    assert log.n_samples == 10
    np.testing.assert_array_equal(log.time, np.array([0.01 * i for i in range(10)]).round(2))


def test_unit_conversion_to_si(tmp_path):
    n = 20
    t = 0.01 * np.arange(n)
    si = {
        "time": t, "slew_angle": 0.3 * t, "slew_rate": np.full(n, 0.3), "luff_angle": 1.1 - 0.02 * t,
        "luff_rate": np.full(n, -0.02), "cable_length": 5.0 + t, "cable_rate": np.full(n, 1.0),
        "p_slew_a": 1.5e6 + 1e5 * t, "p_slew_b": 2.0e6 - 1e4 * t, "p_luff_piston": 1.6e7 + 1e3 * t,
        "p_luff_rod": 2.2e6 + t, "valve_slew": 0.5 * np.sin(t), "grab_z": 9.0 - t,
    }
    units = {"time": ("ms", 1e3), "slew_angle": ("deg", 180 / math.pi), "slew_rate": ("deg/s", 180 / math.pi),
             "luff_angle": ("deg", 180 / math.pi), "luff_rate": ("rad/s", 1.0), "cable_length": ("mm", 1e3),
             "cable_rate": ("mm/s", 1e3), "p_slew_a": ("bar", 1e-5), "p_slew_b": ("kPa", 1e-3),
             "p_luff_piston": ("MPa", 1e-6), "p_luff_rod": ("Pa", 1.0), "valve_slew": ("%", 100.0),
             "grab_z": ("m", 1.0)}
    header = [f"{name}[{units[name][0]}]" for name in si]
    rows = [[repr(float(si[name][i] * units[name][1])) for name in si] for i in range(n)]
    si_path = tmp_path / "si.csv"
    write_log(si_path, si)
    converted = read_log(write_csv(tmp_path, header, rows, name="units.csv"))
    reference = read_log(si_path)
    assert converted.units["slew_angle"] == "deg" and reference.units["slew_angle"] == ""
    for name in si:
        # Each value went through one scaling to the file unit and one back:
        # two roundings, so a few ulp (rtol 1e-14 is ~50 ulp).
        np.testing.assert_allclose(converted[name], reference[name], rtol=1e-14, atol=0, err_msg=name)


def test_full_stroke_in_percent_is_exactly_one(tmp_path):
    header = HEADER[:-1] + ["valve_slew[%]"]
    rows = set_cell(set_cell(good_rows(), 2, "valve_slew", "100"), 3, "valve_slew", "-100")
    log = read_log(write_csv(tmp_path, header, rows))
    assert log["valve_slew"][1] == 1.0 and log["valve_slew"][2] == -1.0


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_write_then_read_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(7)
    n = 500
    t = np.cumsum(0.01 + 1e-4 * rng.standard_normal(n))
    columns = {
        "time": t, "slew_angle": rng.standard_normal(n), "luff_angle": 1.1 + 0.01 * rng.standard_normal(n),
        "cable_length": np.full(n, 8.0), "p_slew_a": 1e6 * rng.random(n), "p_luff_rod": 1e6 * rng.random(n),
        "valve_luff": rng.uniform(-1, 1, n), "oil_temperature": 40 + rng.random(n),
    }
    columns["p_slew_a"][[3, 4, 100]] = np.nan  # dropouts
    path = tmp_path / f"out{suffix}"
    write_log(path, columns, comments=("written by the twin", "run 7"))
    with pytest.warns(LogDropoutWarning, match=r"'p_slew_a': 3 empty cells"):
        log = read_log(path)
    assert log.comments == ("written by the twin", "run 7")
    assert list(log.columns) == list(columns)
    for name, values in columns.items():
        np.testing.assert_array_equal(log[name], values, err_msg=name)  # bit-exact
    np.testing.assert_array_equal(log.dropouts["p_slew_a"], [3, 4, 100])
    assert log.dropouts["p_luff_rod"].size == 0


def test_unlisted_columns_are_kept_raw(tmp_path):
    header = HEADER + ["oil_temp", "note", "depth[mm]"]
    rows = [r + [f"{40 + i}", "ok" if i % 2 else "", "1500"] for i, r in enumerate(good_rows())]
    rows[4][-3] = ""  # empty cells are fine in an ignored column
    log = read_log(write_csv(tmp_path, header, rows))
    assert log["oil_temp"].dtype == np.float64 and math.isnan(log["oil_temp"][4]) and log["oil_temp"][5] == 45.0
    assert log["note"].dtype.kind == "U" and log["note"][1] == "ok"
    # No unit conversion for a column the spec does not list.
    assert log["depth"][0] == 1500.0 and log.units["depth"] == "mm"


def test_arrays_are_read_only_and_missing_column_is_named(tmp_path):
    log = read_log(write_csv(tmp_path, HEADER, good_rows()))
    with pytest.raises(ValueError):
        log["slew_angle"][0] = 1.0
    with pytest.raises(KeyError, match=r"run\.csv: no column 'grab_x'"):
        log["grab_x"]


def test_rate_is_derived_when_not_logged(tmp_path):
    # slew_angle = sin(w t) sampled with jitter. np.gradient on uneven steps is
    # second order inside: error <= w^3 h^2 / 3 ~ 3.4e-5 for w = 1, h <= 0.0101;
    # first order at the two ends: error <= w^2 h / 2 ~ 5.1e-3.
    rng = np.random.default_rng(1)
    t = np.cumsum(np.full(400, 0.01) + rng.uniform(-1e-4, 1e-4, 400))
    columns = {"time": t, "slew_angle": np.sin(t), "luff_angle": np.full(400, 1.1),
               "cable_length": 5.0 + 0.2 * t, "cable_rate": np.full(400, 0.2)}
    path = tmp_path / "r.csv"
    write_log(path, columns)
    log = read_log(path)
    derived = log.rate("slew_angle")
    assert np.max(np.abs(derived[1:-1] - np.cos(t[1:-1]))) < 3.4e-5
    assert np.max(np.abs(derived[[0, -1]] - np.cos(t[[0, -1]]))) < 5.1e-3
    # Constant luff angle: zero up to the roundoff of the uneven-step weights
    # (~1.1 / 0.01 * 1e-16 ~ 1e-14).
    np.testing.assert_allclose(log.rate("luff_angle"), 0.0, atol=1e-12)
    assert log.rate("cable_length") is log["cable_rate"]
    with pytest.raises(ValueError, match="rate\\(\\) takes one of"):
        log.rate("time")


def test_crlf_and_byte_order_mark_are_accepted(tmp_path):
    path = tmp_path / "win.csv"
    text = "\r\n".join(["# c", ",".join(HEADER)] + [",".join(r) for r in good_rows()]) + "\r\n"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    log = read_log(path)
    assert log.comments == ("c",) and log.n_samples == 10


# --- errors: file ---------------------------------------------------------

def test_unsupported_suffix(tmp_path):
    path = tmp_path / "run.txt"
    path.write_text("time\n", encoding="utf-8")
    assert "unsupported file type '.txt'" in log_error(path)
    with pytest.raises(LogError, match=r"run\.xlsx: unsupported file type"):
        write_log(tmp_path / "run.xlsx", {"time": np.arange(3.0)})


def test_not_utf8_names_file_and_line(tmp_path):
    path = write_csv(tmp_path, HEADER, good_rows())
    raw = path.read_bytes().replace(b"recorder test", b"recorder \xe9")
    path.write_bytes(raw)
    assert "line 1: not UTF-8" in log_error(path)


def test_no_header(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("# only a comment\n", encoding="utf-8")
    assert "no header row" in log_error(path)


def test_no_data_rows(tmp_path):
    assert log_error(write_csv(tmp_path, HEADER, [])).endswith(": no data rows")


def test_one_data_row_has_no_sample_period(tmp_path):
    assert "only 1 data row" in log_error(write_csv(tmp_path, HEADER, good_rows(1)))


def test_wrong_field_count_names_row_and_line(tmp_path):
    rows = good_rows()
    rows[5] = rows[5][:-1]
    assert log_error(write_csv(tmp_path, HEADER, rows)) == \
        f"{tmp_path / 'run.csv'}: row 6 (line 8): 5 fields, the header has 6"


def test_blank_line_between_rows_is_a_bad_row(tmp_path):
    rows = good_rows()
    rows[2] = []
    assert "row 3 (line 5): 0 fields" in log_error(write_csv(tmp_path, HEADER, rows))


# --- errors: header -------------------------------------------------------

@pytest.mark.parametrize("column", ["time", "slew_angle", "luff_angle", "cable_length"])
def test_missing_required_column(tmp_path, column):
    j = HEADER.index(column)
    header = HEADER[:j] + HEADER[j + 1:]
    rows = [r[:j] + r[j + 1:] for r in good_rows()]
    assert f"column '{column}': missing required column" in log_error(write_csv(tmp_path, header, rows))


def test_unknown_unit_names_the_column(tmp_path):
    header = ["time", "slew_angle[grad]"] + HEADER[2:]
    assert "column 'slew_angle[grad]': unknown unit 'grad' (accepted for angle: rad, deg)" in log_error(write_csv(tmp_path, header, good_rows()))


def test_unknown_unit_in_an_unlisted_column(tmp_path):
    header = HEADER + ["oil_temp[degC]"]
    rows = [r + ["40"] for r in good_rows()]
    assert "column 'oil_temp[degC]': unknown unit 'degC'" in log_error(write_csv(tmp_path, header, rows))


@pytest.mark.parametrize("column,unit", [
    ("slew_angle", "m"), ("luff_angle", "rad/s"), ("cable_length", "deg"), ("time", "deg"),
    ("slew_rate", "m/s"), ("luff_rate", "deg"), ("cable_rate", "rad/s"), ("cable_rate", "mm"),
    ("p_slew_a", "m"), ("p_luff_rod", "%"), ("valve_slew", "bar"), ("valve_luff", "rad"),
    ("grab_x", "deg"), ("grab_z", "m/s"),
])
def test_unit_must_fit_the_columns_quantity(tmp_path, column, unit):
    header = list(HEADER)
    rows = good_rows()
    if column in header:
        header[header.index(column)] = f"{column}[{unit}]"
    else:
        header.append(f"{column}[{unit}]")
        rows = [r + ["0"] for r in rows]
    message = log_error(write_csv(tmp_path, header, rows))
    assert f"column '{column}[{unit}]': unit '{unit}' does not fit" in message


@pytest.mark.parametrize("header_cell", ["slew_angle[deg", "slew_angle]deg[", "slew_angle[deg]x", "slew_angle[[deg]]"])
def test_malformed_unit_brackets(tmp_path, header_cell):
    header = ["time", header_cell] + HEADER[2:]
    assert "malformed unit brackets" in log_error(write_csv(tmp_path, header, good_rows()))


def test_duplicate_column(tmp_path):
    header = HEADER + ["slew_angle[deg]"]
    rows = [r + ["0.1"] for r in good_rows()]
    message = log_error(write_csv(tmp_path, header, rows))
    assert "column 'slew_angle': duplicate column ('slew_angle' and 'slew_angle[deg]'" in message


def test_empty_column_name(tmp_path):
    header = HEADER + [""]
    rows = [r + ["1"] for r in good_rows()]
    assert "column 7 (''): empty column name" in log_error(write_csv(tmp_path, header, rows))


# --- errors: values -------------------------------------------------------

@pytest.mark.parametrize("column", HEADER)
def test_non_numeric_value_names_file_column_row_and_line(tmp_path, column):
    rows = set_cell(set_cell(good_rows(), 3, column, "abc"), 7, column, "xyz")
    assert log_error(write_csv(tmp_path, HEADER, rows)) == \
        f"{tmp_path / 'run.csv'}: column '{column}' row 3 (line 5): non-numeric value 'abc'"


def test_non_numeric_value_in_an_optional_listed_column(tmp_path):
    header = HEADER + ["grab_x[mm]"]
    rows = [r + ["1.0"] for r in good_rows()]
    rows[8][-1] = "1,0".replace(",", ";")
    assert "column 'grab_x' row 9 (line 11): non-numeric value '1;0'" in log_error(write_csv(tmp_path, header, rows))


def test_python_only_number_syntax_is_not_a_number(tmp_path):
    rows = set_cell(good_rows(), 4, "cable_length", "5_0")
    assert "column 'cable_length' row 4 (line 6): non-numeric value '5_0'" in log_error(write_csv(tmp_path, HEADER, rows))


@pytest.mark.parametrize("column", ["slew_angle", "luff_angle", "cable_length"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_in_a_required_column(tmp_path, column, value):
    rows = set_cell(good_rows(), 5, column, value)
    assert f"column '{column}' row 5 (line 7): non-finite value '{value}'" in log_error(write_csv(tmp_path, HEADER, rows))


def test_nan_text_in_a_pressure_column_is_not_a_dropout(tmp_path):
    rows = set_cell(good_rows(), 2, "p_slew_a", "NaN")
    assert "column 'p_slew_a' row 2 (line 4): non-finite value 'NaN'" in log_error(write_csv(tmp_path, HEADER, rows))


@pytest.mark.parametrize("column", ["time", "slew_angle", "valve_slew"])
def test_empty_cell_outside_pressure_columns(tmp_path, column):
    rows = set_cell(good_rows(), 6, column, "")
    assert f"column '{column}' row 6 (line 8): empty cell" in log_error(write_csv(tmp_path, HEADER, rows))


def test_pressure_dropouts_become_nan_and_are_reported(tmp_path):
    header = HEADER + ["p_luff_piston[bar]"]
    rows = [r + ["160.5"] for r in good_rows(20)]
    for row in (3, 4, 9, 12, 15, 18, 19):
        rows[row - 1][-1] = ""
    rows[10][HEADER.index("p_slew_a")] = " "
    path = write_csv(tmp_path, header, rows)
    with pytest.warns(LogDropoutWarning) as record:
        log = read_log(path)
    messages = [str(w.message) for w in record]
    assert messages == [
        f"{path}: column 'p_slew_a': 1 empty cell (sensor dropouts, NaN in the log) at row 11 (line 13)",
        f"{path}: column 'p_luff_piston': 7 empty cells (sensor dropouts, NaN in the log) at row 3 (line 5), "
        "row 4 (line 6), row 9 (line 11), row 12 (line 14), row 15 (line 17), ...",
    ]
    np.testing.assert_array_equal(log.dropouts["p_luff_piston"], [2, 3, 8, 11, 14, 17, 18])
    np.testing.assert_array_equal(log.dropouts["p_slew_a"], [10])
    assert np.isnan(log["p_luff_piston"][[2, 3, 8, 11, 14, 17, 18]]).all()
    assert log["p_luff_piston"][0] == 160.5e5


@pytest.mark.parametrize("header_cell,value,shown", [("valve_slew", "1.2", "1.2 outside -1 ... 1"),
                                                    ("valve_slew", "-1.0001", "-1.0001 outside -1 ... 1"),
                                                    ("valve_slew[%]", "120", "120.0 outside -100 ... 100 %")])
def test_valve_command_outside_range(tmp_path, header_cell, value, shown):
    header = HEADER[:-1] + [header_cell]
    rows = set_cell(good_rows(), 4, "valve_slew", value)
    assert f"column 'valve_slew' row 4 (line 6): valve command {shown}" in log_error(write_csv(tmp_path, header, rows))


@pytest.mark.parametrize("value", ["0.03", "0.02"])
def test_time_must_strictly_increase(tmp_path, value):
    rows = set_cell(good_rows(), 5, "time", value)  # row 4 is at 0.03
    message = log_error(write_csv(tmp_path, HEADER, rows))
    assert f"column 'time' row 5 (line 7): time {float(value)!r} s is not after the previous row's 0.03 s" in message


def test_time_in_ms_is_checked_after_conversion(tmp_path):
    header = ["time[ms]"] + HEADER[1:]
    rows = good_rows()
    for i, r in enumerate(rows):
        r[0] = str(10 * i)
    log = read_log(write_csv(tmp_path, header, rows))
    assert log.sample_period_s == pytest.approx(0.01, rel=1e-12)


def test_gap_is_reported_with_row_and_both_times(tmp_path):
    rows = good_rows(20)
    for i in range(12, 20):  # 0.11 -> 0.18: a step of 7 periods
        rows[i][0] = f"{0.01 * (i + 6):.2f}"
    path = write_csv(tmp_path, HEADER, rows)
    with pytest.raises(LogError) as info:
        read_log(path)
    message = str(info.value)
    assert message.startswith(f"{path}: column 'time' row 13 (line 15): gap of 0.07 s from t = 0.11 s (row 12) "
                              "to t = 0.18 s (row 13)")
    assert info.value.gap.row == 13
    assert (info.value.gap.t_before_s, info.value.gap.t_after_s) == (0.11, 0.18)
    # The same file passes when the caller allows 8 periods.
    assert read_log(path, max_gap_periods=8.0).n_samples == 20


def test_dropped_samples_below_the_gap_limit_pass(tmp_path):
    rows = good_rows(20)
    del rows[10:14]  # 0.09 -> 0.14: 5 periods, not longer than 5
    assert read_log(write_csv(tmp_path, HEADER, rows)).n_samples == 16


def test_step_of_exactly_the_limit_is_no_gap():
    # 0.14 - 0.09 is 5.000000000000002 periods of 0.01 in binary: still no gap.
    t = np.array([0.07, 0.08, 0.09, 0.14, 0.15, 0.16, 0.17])
    assert find_gaps(t) == ()
    assert len(find_gaps(t, max_gap_periods=4.99)) == 1


def test_find_gaps_lists_every_gap():
    t = np.array([0.0, 0.1, 0.2, 0.9, 1.0, 1.1, 2.0, 2.1])
    gaps = find_gaps(t)
    assert [(g.row, g.t_before_s, g.t_after_s) for g in gaps] == [(4, 0.2, 0.9), (7, 1.1, 2.0)]


def test_max_gap_periods_must_be_positive(tmp_path):
    with pytest.raises(ValueError, match="max_gap_periods"):
        read_log(write_csv(tmp_path, HEADER, good_rows()), max_gap_periods=0)


# --- Parquet --------------------------------------------------------------

def write_parquet(tmp_path: Path, columns: dict, name="run.parquet") -> Path:
    path = tmp_path / name
    pq.write_table(pa.table(columns), path)
    return path


def parquet_columns(n: int = 10) -> dict:
    return {"time": pa.array(0.01 * np.arange(n)), "slew_angle[deg]": pa.array(np.linspace(0, 9, n)),
            "luff_angle": pa.array(np.full(n, 1.1)), "cable_length": pa.array(np.full(n, 5.0)),
            "p_slew_a[bar]": pa.array(np.full(n, 15.0))}


def test_parquet_with_units_loads(tmp_path):
    log = read_log(write_parquet(tmp_path, parquet_columns()))
    assert log["slew_angle"][-1] == pytest.approx(math.radians(9), rel=1e-15)
    assert log["p_slew_a"][0] == 15.0e5 and log.units["p_slew_a"] == "bar"


def test_parquet_null_in_pressure_is_a_dropout(tmp_path):
    columns = parquet_columns()
    columns["p_slew_a[bar]"] = pa.array([15.0, None, None] + [15.0] * 7)
    path = write_parquet(tmp_path, columns)
    with pytest.warns(LogDropoutWarning, match=r"run\.parquet: column 'p_slew_a': 2 empty cells .* at row 2, row 3"):
        log = read_log(path)
    np.testing.assert_array_equal(log.dropouts["p_slew_a"], [1, 2])


def test_parquet_null_in_required_column(tmp_path):
    columns = parquet_columns()
    columns["cable_length"] = pa.array([5.0] * 6 + [None] + [5.0] * 3)
    assert "column 'cable_length' row 7: empty cell" in log_error(write_parquet(tmp_path, columns))


def test_parquet_non_numeric_text(tmp_path):
    columns = parquet_columns()
    columns["luff_angle"] = pa.array(["1.1"] * 3 + ["steep"] + ["1.1"] * 6)
    assert log_error(write_parquet(tmp_path, columns)) == \
        f"{tmp_path / 'run.parquet'}: column 'luff_angle' row 4: non-numeric value 'steep'"


def test_parquet_non_numeric_type(tmp_path):
    columns = parquet_columns()
    columns["luff_angle"] = pa.array([True] * 10)
    assert "column 'luff_angle': type bool is not numeric" in log_error(write_parquet(tmp_path, columns))


def test_parquet_nan_in_required_column(tmp_path):
    columns = parquet_columns()
    columns["slew_angle[deg]"] = pa.array([0.0, 1.0, math.inf] + [2.0] * 7)
    assert "column 'slew_angle' row 3: non-finite value 'inf'" in log_error(write_parquet(tmp_path, columns))


def test_parquet_time_rules(tmp_path):
    columns = parquet_columns()
    columns["time"] = pa.array([0.0, 0.01, 0.02, 0.5, 0.51, 0.52, 0.53, 0.54, 0.55, 0.56])
    message = log_error(write_parquet(tmp_path, columns))
    assert "column 'time' row 4: gap of 0.48 s from t = 0.02 s (row 3) to t = 0.5 s (row 4)" in message
    columns["time"] = pa.array([0.0, 0.01, 0.02, 0.02, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09])
    assert "column 'time' row 4: time 0.02 s is not after" in log_error(write_parquet(tmp_path, columns, "b.parquet"))


def test_parquet_missing_required_and_bad_unit(tmp_path):
    columns = parquet_columns()
    del columns["luff_angle"]
    assert "column 'luff_angle': missing required column" in log_error(write_parquet(tmp_path, columns))
    columns = parquet_columns()
    columns["cable_length[deg]"] = columns.pop("cable_length")
    assert "unit 'deg' does not fit" in log_error(write_parquet(tmp_path, columns, "b.parquet"))


def test_not_a_parquet_file(tmp_path):
    path = tmp_path / "run.parquet"
    path.write_text("time,slew_angle\n", encoding="utf-8")
    assert "not a readable Parquet file" in log_error(path)


# --- write_log refuses what breaks the contract ----------------------------

def minimal_columns(n: int = 5) -> dict:
    t = 0.01 * np.arange(n)
    return {"time": t, "slew_angle": t, "luff_angle": np.full(n, 1.1), "cable_length": np.full(n, 5.0)}


@pytest.mark.parametrize("change,expected", [
    (lambda c: c.pop("luff_angle"), r"column 'luff_angle': missing required column"),
    (lambda c: c.__setitem__("slew_angle[deg]", c.pop("slew_angle")), r"column 'slew_angle\[deg\]': not a bare"),
    (lambda c: c.__setitem__("valve_luff", np.full(5, 2.0)), r"column 'valve_luff' row 1: valve command 2.0"),
    (lambda c: c.__setitem__("time", np.array([0, 0.01, 0.01, 0.03, 0.04])), r"column 'time' row 3: time"),
    (lambda c: c.__setitem__("slew_angle", np.array([0, np.nan, 0, 0, 0])), r"column 'slew_angle' row 2: non-finite"),
    (lambda c: c.__setitem__("cable_length", np.ones(4)), r"columns differ in length"),
    (lambda c: c.__setitem__("luff_angle", np.array(["a"] * 5)), r"column 'luff_angle': dtype <U1 is not numeric"),
])
def test_write_log_refuses_invalid_columns(tmp_path, change, expected):
    columns = minimal_columns()
    change(columns)
    path = tmp_path / "bad.csv"
    with pytest.raises(LogError, match=r"bad\.csv: " + expected):
        write_log(path, columns)
    assert not path.exists()


def test_write_log_refuses_multi_line_comment(tmp_path):
    with pytest.raises(LogError, match="single line"):
        write_log(tmp_path / "c.csv", minimal_columns(), comments=("a\nb",))


def test_write_log_does_not_freeze_the_callers_arrays(tmp_path):
    columns = minimal_columns()
    columns["note"] = np.array(["x"] * 5)
    write_log(tmp_path / "w.csv", columns)
    columns["note"][0] = "y"
    assert read_log(tmp_path / "w.csv")["note"][0] == "x"


# --- values that overflow, empty brackets, big integers, missing files ------

@pytest.mark.parametrize("header_cell,value", [("p_slew_a[bar]", "1e308"), ("p_slew_a[kPa]", "-1e306"),
                                               ("p_slew_a[MPa]", "2e303")])
def test_value_that_overflows_in_si_is_refused(tmp_path, header_cell, value):
    header = list(HEADER)
    column = header_cell.split("[")[0]
    header[header.index(column)] = header_cell
    rows = set_cell(good_rows(), 4, column, value)
    unit = header_cell.split("[")[1].rstrip("]")
    assert log_error(write_csv(tmp_path, header, rows)) == (
        f"{tmp_path / 'run.csv'}: column '{column}' row 4 (line 6): value {value} {unit} overflows to "
        f"infinity in Pa (beyond the largest 64-bit float)")


def test_value_that_overflows_in_si_is_refused_in_parquet(tmp_path):
    columns = parquet_columns()
    columns["p_slew_a[bar]"] = pa.array([15.0] * 8 + [1e308, 15.0])
    assert log_error(write_parquet(tmp_path, columns)) == (
        f"{tmp_path / 'run.parquet'}: column 'p_slew_a' row 9: value 1e+308 bar overflows to infinity in Pa "
        f"(beyond the largest 64-bit float)")


def test_time_step_that_overflows_is_refused(tmp_path):
    rows = good_rows(3)
    rows[0][0], rows[1][0], rows[2][0] = "-1.7e308", "1.7e308", "1.75e308"
    message = log_error(write_csv(tmp_path, HEADER, rows))
    assert "column 'time' row 2 (line 4): the step from -1.7e+308 s to 1.7e+308 s overflows a 64-bit float" in message


@pytest.mark.parametrize("header_cell", ["time[]", "slew_angle[ ]", "note[]"])
def test_empty_unit_brackets_are_refused(tmp_path, header_cell):
    name = header_cell.split("[")[0]
    header = [header_cell if h == name else h for h in HEADER]
    rows = good_rows()
    if name not in HEADER:
        header.append(header_cell)
        rows = [r + ["1"] for r in rows]
    assert log_error(write_csv(tmp_path, header, rows)) == (
        f"{tmp_path / 'run.csv'}: column {header_cell!r}: empty unit brackets "
        f"(write name[unit], or the bare name for the SI unit)")


def test_parquet_integer_beyond_2_53_in_a_listed_column_is_refused_naming_it(tmp_path):
    columns = parquet_columns()
    columns["cable_length[mm]"] = pa.array([5000] * 6 + [2**53 + 1] + [5000] * 3, type=pa.int64())
    del columns["cable_length"]
    assert log_error(write_parquet(tmp_path, columns)) == (
        f"{tmp_path / 'run.parquet'}: column 'cable_length' row 7: integer 9007199254740993 is not exactly "
        f"representable as a 64-bit float (beyond 2**53); write the column as float64")


def test_parquet_integers_that_a_float_holds_exactly_are_read_exactly(tmp_path):
    columns = parquet_columns()
    columns["time[ms]"] = pa.array(10 * np.arange(10), type=pa.int64())
    del columns["time"]
    columns["counter"] = pa.array([2**60 + k * 2**10 for k in range(10)], type=pa.uint64())
    columns["p_slew_b"] = pa.array([1500000, None] + [1500000] * 8, type=pa.int32())
    with pytest.warns(LogDropoutWarning):
        log = read_log(write_parquet(tmp_path, columns))
    np.testing.assert_array_equal(log.time, 0.01 * np.arange(10))
    assert log["counter"].dtype == np.float64 and int(log["counter"][9]) == 2**60 + 9 * 2**10
    assert np.isnan(log["p_slew_b"][1]) and log["p_slew_b"][0] == 1.5e6


def test_parquet_unlisted_integer_column_beyond_2_53_is_kept_exactly(tmp_path):
    # An unlisted column is kept and ignored (spec), never rounded: its
    # integers stay exact, as text, like any column that is not all floats.
    columns = parquet_columns()
    stamps = [1_765_000_000_000_000_001 + k for k in range(9)] + [None]
    columns["epoch_ns"] = pa.array(stamps, type=pa.int64())
    log = read_log(write_parquet(tmp_path, columns))
    assert list(log["epoch_ns"]) == [str(s) for s in stamps[:9]] + [""]


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_missing_file_is_a_file_not_found_error_with_its_name(tmp_path, suffix):
    path = tmp_path / f"absent{suffix}"
    with pytest.raises(FileNotFoundError) as info:
        read_log(path)
    assert info.value.filename == str(path) and info.value.strerror


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_cli_names_a_missing_log(tmp_path, capsys, suffix):
    from grabtwin.cli import main

    path = tmp_path / f"absent{suffix}"
    datasheet = SAMPLE_DIR / "sample-01-slew90-L05.toml"
    assert main(["simulate", str(datasheet), str(path), "--out", str(tmp_path / "sim.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "None" not in err and "Traceback" not in err
    assert f"{path}: " in err


def test_cli_refuses_an_overflowing_log_with_one_line(tmp_path, capsys):
    from grabtwin.cli import main

    header = ["time", "slew_angle", "luff_angle", "cable_length", "p_slew_a[bar]"]
    rows = [[f"{0.01 * i:.2f}", "0", "1.1", "5.0", "1e308" if i == 2 else "15"] for i in range(5)]
    path = write_csv(tmp_path, header, rows)
    datasheet = SAMPLE_DIR / "sample-01-slew90-L05.toml"
    assert main(["simulate", str(datasheet), str(path), "--out", str(tmp_path / "sim.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{path}: column 'p_slew_a' row 3 (line 5): value 1e308 bar overflows to infinity" in err
