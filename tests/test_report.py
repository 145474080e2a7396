"""``grabtwin report``: the commissioning report (grabtwin.commissioning).

The inputs are made once for the module, each by what really writes it: a
small calibration (grabtwin.calibrate), a small frequency map
(grabtwin.assist.mode_survey.survey) and a tuning directory written here in
the format ``grabtwin tune`` writes (make_tuning_dir: real closed-loop runs
of the full twin at one cable length, their figures and a decay plot), until
the tune command itself exists. The report is opened offline in Debian's
chromium (playwright); a missing browser fails the tests, saying how to
install it: they never skip.
"""

from __future__ import annotations

import base64
import csv
import json
import math
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from conftest import FIXTURES, SAMPLE_DIR

DATASHEET = SAMPLE_DIR / "sample-01-slew90-L05.toml"
LOG = SAMPLE_DIR / "sample-01-slew90-L05.csv"
GAINS_FILE = FIXTURES / "damping-sample.toml"
COMMAND = [sys.executable, "-m", "grabtwin.commissioning.command"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ONE_FACTOR = """
[factors."grab.com_below_attachment_m"]
low = 2.0
high = 5.0
"""

GAINS_COLUMNS = ("cable_length", "damping_ratio", "frequency_ratio", "pole_ratio", "cost", "residual_ratio",
                 "end_error_deg", "added_periods", "within_pressures")
BASELINE_COLUMNS = ("cable_length", "method", "frequency_error", "residual_ratio", "residual_amplitude_m",
                    "end_error_deg", "overshoot_deg", "added_time_s", "added_periods", "within_pressures",
                    "valve_min", "valve_max")
TUNE_COST = "residual_ratio + 0.1 * |added_periods| (the fixture's stand-in for grabtwin tune's cost)"


# -- the tuning directory, as grabtwin tune writes it ------------------------------------

def make_tuning_dir(out: Path, cable_length_m: float = 5.0) -> Path:
    """damping.toml, gains.csv, baselines.csv, tune.json, decay.png and
    decay_L{length:g}m.png from real closed-loop runs at one cable length:
    without a controller, the damping (the sample gains) at 0 and +-15 %
    frequency error (the cable length told wrong) and the ZVD shaper."""
    import time

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from grabtwin.assist.closed_loop import (SlewManoeuvre, cable_length_for_frequency_error, run_closed_loop,
                                            slew_figures)
    from grabtwin.assist.damping import DampingController, DampingSettings, read_damping_file, write_damping_file
    from grabtwin.assist.shaping import InputShaper

    start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    ds, sample = read_damping_file(GAINS_FILE)
    gains = sample.at(cable_length_m)
    settings = DampingSettings((gains,), valve_limit=sample.valve_limit)
    write_damping_file(out / "damping.toml", DATASHEET, settings)

    # The standard slew-and-stop, its grab left to swing 2 periods (not 4) after the residual's window:
    # the figures need one, and the runs are a third shorter.
    manoeuvre = SlewManoeuvre(after_stop_periods=2.0)
    uncontrolled = run_closed_loop(ds, cable_length_m, None, manoeuvre)
    runs = {("uncontrolled", 0.0): uncontrolled}
    for method, error in (("damping", 0.0), ("damping", 0.15), ("damping", -0.15), ("zvd", 0.0)):
        told = None if error == 0.0 else cable_length_for_frequency_error(ds, cable_length_m, error)
        controller = (DampingController.from_file(out / "damping.toml") if method == "damping"
                      else InputShaper(ds, method))
        runs[(method, error)] = run_closed_loop(ds, cable_length_m, controller, manoeuvre, fed_cable_length_m=told)
    figures = {key: slew_figures(ds, run, uncontrolled) for key, run in runs.items()}

    tuned = figures[("damping", 0.0)]
    cost = tuned.residual_ratio + 0.1 * abs(tuned.added_periods)
    with (out / "gains.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(GAINS_COLUMNS)
        w.writerow([repr(cable_length_m), repr(gains.damping_ratio), repr(gains.frequency_ratio),
                    repr(gains.pole_ratio), repr(cost), repr(tuned.residual_ratio), repr(tuned.end_error_deg),
                    repr(tuned.added_periods), int(tuned.within_pressures)])
    with (out / "baselines.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(BASELINE_COLUMNS)
        for (method, error), fig in figures.items():
            w.writerow([repr(cable_length_m), method, repr(error), repr(fig.residual_ratio),
                        repr(fig.residual_amplitude_m), repr(fig.end_error_deg), repr(fig.overshoot_deg),
                        repr(fig.added_time_s), repr(fig.added_periods), int(fig.within_pressures),
                        repr(fig.valve_min), repr(fig.valve_max)])

    # decay.png: every run; decay_L5m.png: the right frequency only.
    for name, keep in (("decay.png", lambda error: True), (f"decay_L{cable_length_m:g}m.png", lambda e: e == 0.0)):
        fig, ax = plt.subplots(figsize=(8.0, 3.2))
        for (method, error), run in runs.items():
            if keep(error):
                label = method if error == 0.0 else f"{method} {error:+.0%}"
                ax.plot(run.columns["time"], run.columns["swing_tangential"], lw=1.0, label=label)
        ax.axvline(uncontrolled.stop_s, color="k", lw=0.6, alpha=0.5)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("tangential swing [m]")
        ax.set_title(f"the swing after a 90 deg slew, cable {cable_length_m:g} m", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / name, dpi=80)
        plt.close(fig)

    (out / "tune.json").write_text(json.dumps({
        "datasheet": str(DATASHEET), "cable_lengths_m": [cable_length_m], "cost": TUNE_COST,
        "frequency_errors": [0.0, 0.15, -0.15], "wall_s": time.perf_counter() - start,
    }, indent=2) + "\n", encoding="utf-8")
    return out


# -- the inputs and the report, once for the module -------------------------------------------

@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    """A calibration, a frequency map and a tuning directory, made side by
    side (three processes: the tuning runs take longest)."""
    base = tmp_path_factory.mktemp("report-inputs")
    factors = base / "factors.toml"
    factors.write_text(ONE_FACTOR, encoding="utf-8")
    out = {"calibration": base / "cal", "modes": base / "modes", "tuning": base / "tune"}
    tests_dir = Path(__file__).resolve().parent
    commands = {
        "tuning": [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(tests_dir)!r}); "
                   f"from pathlib import Path; import test_report; "
                   f"test_report.make_tuning_dir(Path({str(out['tuning'])!r}))"],
        "calibration": [sys.executable, "-m", "grabtwin.cli", "calibrate", str(DATASHEET), str(LOG), "--out",
                        str(out["calibration"]), "--factors", str(factors), "--runs", "2", "--refine", "2",
                        "--workers", "1"],
        "modes": [sys.executable, "-m", "grabtwin.cli", "modes", str(DATASHEET), "--out", str(out["modes"]),
                  "--cable-length", "5:12:2", "--luff", "55:75:3"],
    }
    procs = {k: subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k, c in commands.items()}
    for k, p in procs.items():
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, (k, stdout, stderr)
    return out


def run_report(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([*COMMAND, *map(str, args)], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def report(dirs, tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "report.html"
    done = run_report(dirs["calibration"], dirs["modes"], dirs["tuning"], "--out", path)
    assert done.returncode == 0, done.stderr
    assert f"wrote {path}" in done.stdout
    return path


# -- reading the HTML -------------------------------------------------------------------------

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}
MAIN_KINDS = {"html", "head", "body", "header", "footer", "section", "div", "table", "thead", "tbody", "tr",
              "th", "td", "p", "h1", "h2", "h3", "ul", "li", "figure", "figcaption", "code", "strong", "a",
              "style", "title", "pre"}


class Node:
    def __init__(self, tag: str, attrs: dict[str, str | None], parent: "Node | None"):
        self.tag, self.attrs, self.parent, self.children = tag, attrs, parent, []

    def text(self) -> str:
        return "".join(c if isinstance(c, str) else c.text() for c in self.children)

    def iter(self):
        yield self
        for c in self.children:
            if isinstance(c, Node):
                yield from c.iter()

    def classes(self) -> set[str]:
        return set((self.attrs.get("class") or "").split())


class Tree(HTMLParser):
    """The document as nodes; ``problems``: every tag closed out of order or
    never closed (of the main kinds)."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.root = Node("#document", {}, None)
        self.stack = [self.root]
        self.problems: list[str] = []
        self.feed(text)
        self.close()
        for node in self.stack[1:]:
            if node.tag in MAIN_KINDS:
                self.problems.append(f"<{node.tag}> never closed")

    def handle_starttag(self, tag, attrs):
        node = Node(tag, dict(attrs), self.stack[-1])
        self.stack[-1].children.append(node)
        if tag not in VOID:
            self.stack.append(node)

    def handle_startendtag(self, tag, attrs):
        self.stack[-1].children.append(Node(tag, dict(attrs), self.stack[-1]))

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if self.stack[-1].tag == tag:
            self.stack.pop()
            return
        self.problems.append(f"</{tag}> closes <{self.stack[-1].tag}>")
        for k in range(len(self.stack) - 1, 0, -1):
            if self.stack[k].tag == tag:
                del self.stack[k:]
                break

    def handle_data(self, data):
        self.stack[-1].children.append(data)

    def find(self, tag: str | None = None, cls: str | None = None) -> list[Node]:
        return [n for n in self.root.iter()
                if (tag is None or n.tag == tag) and (cls is None or cls in n.classes())]


def table_rows(table: Node) -> list[list[str]]:
    """The body rows of a table, as the cells' texts."""
    body = next(n for n in table.children if isinstance(n, Node) and n.tag == "tbody")
    return [[c.text().strip() for c in tr.children if isinstance(c, Node) and c.tag in ("td", "th")]
            for tr in body.children if isinstance(tr, Node) and tr.tag == "tr"]


def table_head(table: Node) -> list[str]:
    return [th.text().strip() for th in table.iter() if th.tag == "th"]


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tree(report):
    return Tree(report.read_text(encoding="utf-8"))


# -- the report -------------------------------------------------------------------------------

def test_the_report_is_one_self_contained_file(report, tree, dirs):
    text = report.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    # Nothing loaded from anywhere: every src and href is a data: URI or a fragment.
    refs = [(n.tag, k, v) for n in tree.root.iter() for k, v in n.attrs.items() if k in ("src", "href")]
    assert refs, "no images, no links?"
    for tag, key, value in refs:
        assert value and (value.startswith("data:") or value.startswith("#")), (tag, key, value[:80])
    assert "http://" not in text and "https://" not in text
    assert not tree.find("script") and not tree.find("link") and not tree.find("iframe")
    assert "url(" not in text and "@import" not in text
    # Each fragment names an element of the page.
    ids = {n.attrs.get("id") for n in tree.root.iter()}
    for _, key, value in refs:
        if value.startswith("#"):
            assert value[1:] in ids, value


def test_every_image_is_an_embedded_png(tree, dirs):
    images = tree.find("img")
    # spectra + design plot, the two heat maps, decay.png + decay_L5m.png
    assert len(images) == 6
    for img in images:
        src = img.attrs["src"]
        prefix = "data:image/png;base64,"
        assert src.startswith(prefix), src[:40]
        data = base64.b64decode(src[len(prefix):], validate=True)
        assert data.startswith(PNG_SIGNATURE), img.attrs.get("alt")
    names = [img.attrs["alt"] for img in images]
    assert {"fid_design.png", "frequency.png", "pressure_gain.png", "decay.png", "decay_L5m.png"} <= set(names)
    assert any(n.startswith("spectra_") for n in names)


def test_the_html_is_well_formed(tree):
    assert tree.problems == []
    assert [n.tag for n in tree.root.children if isinstance(n, Node)] == ["html"]


def test_the_header_names_the_machine_the_version_and_the_directories(tree, dirs):
    from grabtwin.commissioning.report import grabtwin_version
    from grabtwin.io.datasheet import load_datasheet

    header = tree.find("header")[0].text()
    assert load_datasheet(DATASHEET).machine.name in header
    assert grabtwin_version() in header
    assert re.search(r"generated\s*\d{4}-\d\d-\d\d \d\d:\d\d", header)
    for d in dirs.values():
        assert str(d.resolve()) in header
    assert [n.attrs["id"] for n in tree.find("section")] == ["s1-calibration", "s2-modes", "s3-tuning"]


def test_the_fid_before_and_after_are_result_jsons(tree, dirs):
    from grabtwin.commissioning.report import format_fid

    result = json.loads((dirs["calibration"] / "result.json").read_text())
    (before,) = tree.find(cls="fid-before")
    (after,) = tree.find(cls="fid-after")
    assert before.text() == format_fid(result["fid_initial"])
    assert after.text() == format_fid(result["fid"])
    # The parameter table: one row per calibrated parameter, datasheet and calibrated values.
    (table,) = tree.find("table", "parameters")
    rows = table_rows(table)
    assert [r[0] for r in rows] == [f["key"] for f in result["factors"]]
    for row in rows:
        assert float(row[1]) == pytest.approx(result["parameters"]["initial"][row[0]], rel=1e-5)
        assert float(row[2]) == pytest.approx(result["parameters"]["calibrated"][row[0]], rel=1e-5)


def test_the_swing_decay_and_gain_shown_are_result_jsons(tree, dirs):
    result = json.loads((dirs["calibration"] / "result.json").read_text())
    (table,) = tree.find("table", "swing")
    rows = table_rows(table)
    assert [r[0] for r in rows] == [f"{w['direction']} ({w['source']})" for w in result["swing"]]
    for row, w in zip(rows, result["swing"]):
        assert float(row[1]) == pytest.approx(w["zeta_real"], rel=1e-2)
        assert float(row[3]) == pytest.approx(w["zeta_sim"], rel=1e-2)
        assert float(row[4]) == pytest.approx(w["zeta_sim_at_rest"], rel=1e-2)
        assert float(row[5]) == pytest.approx(w["pressure_per_m_real"] / 1e5, abs=0.05)
        value, ratio = row[7].split(" (×")
        assert float(value) == pytest.approx(w["pressure_per_m_sim"] / 1e5, abs=0.05)
        assert float(ratio.rstrip(")")) == pytest.approx(w["pressure_per_m_sim"] / w["pressure_per_m_real"], abs=0.005)


def test_the_gains_shown_are_gains_csvs(tree, dirs):
    from grabtwin.commissioning.report import format_value

    expected = read_csv(dirs["tuning"] / "gains.csv")
    (table,) = tree.find("table", "gains")
    rows = table_rows(table)
    assert len(rows) == len(expected)
    for row, want in zip(rows, sorted(expected, key=lambda r: float(r["cable_length"]))):
        for k, key in enumerate(("cable_length", "damping_ratio", "frequency_ratio", "pole_ratio", "cost")):
            assert row[k] == format_value(float(want[key])), key
            assert float(row[k]) == pytest.approx(float(want[key]), rel=1e-3), key
        assert float(row[5].rstrip(" %")) == pytest.approx(100 * float(want["residual_ratio"]), abs=0.006)
        assert row[8] == ("yes" if want["within_pressures"] == "1" else "NO")


def test_the_robustness_table_has_a_row_per_baseline(tree, dirs):
    expected = read_csv(dirs["tuning"] / "baselines.csv")
    (table,) = tree.find("table", "robustness")
    rows = table_rows(table)
    assert len(rows) == len(expected) == 5

    def error_text(e: float) -> str:
        return "0 %" if e == 0 else f"{e * 100:+.0f} %"

    shown = sorted((float(r[0]), r[1], r[2], r[3]) for r in rows)
    want = sorted((float(r["cable_length"]), r["method"], error_text(float(r["frequency_error"])),
                   f"{float(r['residual_ratio']) * 100:.2f} %") for r in expected)
    assert shown == want
    # The summary: residual per length and method at each frequency error.
    (summary,) = tree.find("table", "robustness-summary")
    assert table_head(summary)[2:5] == ["residual at -15 %", "residual at 0 %", "residual at +15 %"]
    assert [r[1] for r in table_rows(summary)] == ["uncontrolled", "damping", "zvd"]


def test_the_first_modes_at_the_middle_luff_are_modes_csvs(tree, dirs):
    rows = read_csv(dirs["modes"] / "modes.csv")
    luffs = sorted({float(r["luff_angle"]) for r in rows})
    middle = luffs[1]
    assert math.degrees(middle) == pytest.approx(65.0)
    (table,) = tree.find("table", "first-modes")
    shown = table_rows(table)
    lengths = sorted({float(r["cable_length"]) for r in rows})
    assert len(shown) == len(lengths) == 2
    for row, length in zip(shown, lengths):
        for k, mode in enumerate(("tangential_1", "radial_1"), start=1):
            (want,) = [float(r["freq_hz"]) for r in rows if float(r["cable_length"]) == length
                       and float(r["luff_angle"]) == middle and r["mode"] == mode]
            assert row[k] == f"{want:.4f}"
    section = next(n for n in tree.find("section") if n.attrs["id"] == "s2-modes").text()
    assert "at luff 65° (the middle of the grid)" in section
    summary = json.loads((dirs["modes"] / "modes.json").read_text())
    assert summary["deviations"] in section
    (deviations,) = tree.find("table", "deviations")
    assert len(table_rows(deviations)) == 4  # one row per mode (one engine)


def test_the_tuning_section_shows_the_cost_and_wall_time(tree, dirs):
    section = next(n for n in tree.find("section") if n.attrs["id"] == "s3-tuning").text()
    tune = json.loads((dirs["tuning"] / "tune.json").read_text())
    assert TUNE_COST in section
    assert f"{tune['wall_s']:.1f} s" in section


# -- refusals and missing pieces ------------------------------------------------------------------

def copy_tuning_dir(src: Path, dst: Path) -> Path:
    """A copy of a tuning directory whose damping.toml still finds its datasheet."""
    import shutil

    from grabtwin.assist.damping import read_damping_file, write_damping_file

    shutil.copytree(src, dst)
    _, settings = read_damping_file(src / "damping.toml")
    write_damping_file(dst / "damping.toml", DATASHEET, settings)
    return dst


def test_an_unrecognised_directory_is_refused_naming_it(tmp_path, dirs):
    stray = tmp_path / "holiday-photos"
    stray.mkdir()
    (stray / "beach.png").write_bytes(PNG_SIGNATURE)
    done = run_report(dirs["calibration"], stray, "--out", tmp_path / "r.html")
    assert done.returncode == 2
    assert str(stray) in done.stderr and "result.json" in done.stderr and "gains.csv" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r.html").exists()
    # Half a directory: what it lacks.
    half = tmp_path / "half"
    half.mkdir()
    (half / "modes.csv").write_text("backend\n")
    done = run_report(half, "--out", tmp_path / "r.html")
    assert done.returncode == 2 and str(half) in done.stderr and "lacks modes.json" in done.stderr
    done = run_report(tmp_path / "nowhere", "--out", tmp_path / "r.html")
    assert done.returncode == 2 and "nowhere" in done.stderr


def test_a_malformed_gains_csv_is_refused_naming_the_file(tmp_path, dirs):
    bad = copy_tuning_dir(dirs["tuning"], tmp_path / "tune")
    gains = bad / "gains.csv"
    lines = gains.read_text().splitlines()
    fields = lines[1].split(",")
    fields[1] = "zero point seven"
    gains.write_text("\n".join([lines[0], ",".join(fields)]) + "\n")
    done = run_report(bad, "--out", tmp_path / "r.html")
    assert done.returncode == 2, done.stderr
    assert str(gains) in done.stderr and "damping_ratio" in done.stderr and "line 2" in done.stderr
    # A missing column, and a result.json that is not JSON: the same.
    gains.write_text("cable_length,damping_ratio\n5,0.7\n")
    done = run_report(bad, "--out", tmp_path / "r.html")
    assert done.returncode == 2 and str(gains) in done.stderr and "frequency_ratio" in done.stderr
    import shutil

    cal = tmp_path / "cal"
    shutil.copytree(dirs["calibration"], cal)
    (cal / "result.json").write_text('{"fid": 0.9,')
    done = run_report(cal, "--out", tmp_path / "r.html")
    assert done.returncode == 2 and str(cal / "result.json") in done.stderr and "not JSON" in done.stderr


def test_missing_optional_pieces_are_stated_and_file_text_is_escaped(tmp_path, dirs):
    from grabtwin.commissioning.report import write_report

    sparse = copy_tuning_dir(dirs["tuning"], tmp_path / "tune")
    for name in ("decay.png", "decay_L5m.png", "baselines.csv"):
        (sparse / name).unlink()
    (sparse / "tune.json").write_text(json.dumps({"cost": "<script>alert('x')</script> & more"}))
    result = write_report([sparse], tmp_path / "r.html")
    assert result.sections == (("tuning", sparse),)
    text = (tmp_path / "r.html").read_text()
    page = Tree(text)
    assert page.problems == []
    stated = " ".join(n.text() for n in page.find(cls="missing"))
    assert f"no decay plot (decay.png) in {sparse}" in stated
    assert f"no robustness table (baselines.csv) in {sparse}" in stated
    assert "<script>" not in text and "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; more" in text
    section = page.find("section")[0].text()
    assert "wall time" in section and "not recorded" in section
    assert not page.find("img")


def test_the_help_says_how_directories_are_recognised():
    done = subprocess.run([*COMMAND, "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0
    flat = " ".join(done.stdout.split())
    for words in ("result.json and calibrated.toml", "modes.csv and modes.json", "damping.toml and gains.csv"):
        assert words in flat


# -- in the browser -------------------------------------------------------------------------------

def test_the_report_opens_offline_in_chromium(report, tmp_path):
    from grabtwin.view.browser import BrowserMissing, chromium_path, launch

    try:
        chromium_path()
    except BrowserMissing as exc:
        pytest.fail(str(exc), pytrace=False)  # never a skip: the suite needs the browser
    from playwright.sync_api import sync_playwright

    requested: list[str] = []
    with sync_playwright() as p:
        browser = launch(p)
        try:
            context = browser.new_context(offline=True, viewport={"width": 1200, "height": 900})
            page = context.new_page()
            page.on("request", lambda r: requested.append(r.url))
            page.goto(report.resolve().as_uri(), wait_until="load")
            assert page.title().startswith("Commissioning report: ")
            widths = page.evaluate("Array.from(document.images).map(i => i.complete ? i.naturalWidth : 0)")
            assert len(widths) == 6 and all(w > 0 for w in widths), widths
            assert page.locator("table.robustness tbody tr").count() == 5
            page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
        finally:
            browser.close()
    assert (tmp_path / "report.png").stat().st_size > 10_000
    others = [u for u in requested if not (u.startswith("file:") or u.startswith("data:"))]
    assert others == []
