"""The commissioning report: one self-contained HTML file from the output
directories of ``grabtwin calibrate``, ``grabtwin modes`` and ``grabtwin tune``.

Each directory is recognised by its content (``identify``):

- a calibration directory has result.json and calibrated.toml (and the
  spectra and design plots): FID before and after, the calibrated
  parameters against the datasheet and their bands, the frequency table and
  the spectra;
- a frequency-map directory has modes.csv and modes.json (and
  frequency.png, pressure_gain.png): the heat maps, the first tangential and
  radial frequencies over cable length at the middle luff angle, and the
  deviations modes.json states;
- a tuning directory has damping.toml and gains.csv (and baselines.csv,
  tune.json, decay.png, decay_L{length}m.png): the controller's gains over
  cable length, the decay plots and the robustness table.

The file opens offline: the images are embedded as data: URIs (base64 PNG),
the style sheet is inline, there is no script and no reference to the
network. Everything read from a file is HTML-escaped.

Reading (``read_directory`` and the ``read_*_dir`` functions) is separate
from rendering (``render_report`` and the ``*_section`` functions: pure
functions from the parsed inputs to HTML strings). A file that cannot be
used raises ReportInputError (a ValueError) naming the file and the
problem; an optional piece that is absent is stated in the report ("no
decay plot in DIR"), never silently dropped.
"""

from __future__ import annotations

import base64
import csv
import datetime as _dt
import html
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "KINDS",
    "SIGNATURES",
    "CalibrationInput",
    "Image",
    "ModesInput",
    "ReportInputError",
    "ReportResult",
    "TuningInput",
    "build_report",
    "calibration_section",
    "format_fid",
    "format_percent",
    "format_value",
    "grabtwin_version",
    "identify",
    "modes_section",
    "read_calibration_dir",
    "read_directory",
    "read_modes_dir",
    "read_tuning_dir",
    "render_report",
    "tuning_section",
    "write_report",
]

KINDS = ("calibration", "modes", "tuning")
# The files that make a directory one of KINDS (all of them).
SIGNATURES: dict[str, tuple[str, ...]] = {
    "calibration": ("result.json", "calibrated.toml"),
    "modes": ("modes.csv", "modes.json"),
    "tuning": ("damping.toml", "gains.csv"),
}
TITLES = {"calibration": "Calibration", "modes": "Frequency map", "tuning": "Swing damping tuning"}
WRITERS = {"calibration": "grabtwin calibrate", "modes": "grabtwin modes", "tuning": "grabtwin tune"}

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
GAINS_COLUMNS = ("cable_length", "damping_ratio", "frequency_ratio", "pole_ratio", "cost", "residual_ratio",
                 "end_error_deg", "added_periods", "within_pressures")
BASELINE_COLUMNS = ("cable_length", "method", "frequency_error", "residual_ratio", "residual_amplitude_m",
                    "end_error_deg", "overshoot_deg", "added_time_s", "added_periods", "within_pressures",
                    "valve_min", "valve_max")
METHOD_ORDER = ("uncontrolled", "damping", "pid", "zv", "zvd")
FIRST_MODES = ("tangential_1", "radial_1")
NOT_RECORDED = "not recorded"
# gains.csv and damping.toml are written from the same numbers: beyond this
# relative difference the report says they disagree.
GAINS_TOLERANCE = 1e-6


class ReportInputError(ValueError):
    """A directory or file the report cannot use; the message names it and the problem."""


# -- formatting (what the report shows; the tests compare with these) ----------------------

def format_fid(value: float | None) -> str:
    """A FID as the report (and ``grabtwin calibrate``) shows it: 4 decimals; None: the run failed."""
    return "failed" if value is None else f"{value:.4f}"


def format_value(value: float | None, digits: int = 4) -> str:
    """A number to ``digits`` significant digits; None: '-'; NaN: 'n/a'."""
    if value is None:
        return "-"
    if isinstance(value, float) and math.isnan(value):
        return "n/a"
    return f"{value:.{digits}g}"


def format_percent(ratio: float | None, digits: int = 2) -> str:
    """A ratio as a percentage (0.0123 -> '1.23 %')."""
    if ratio is None:
        return "-"
    if math.isnan(ratio):
        return "n/a"
    return f"{ratio * 100.0:.{digits}f} %"


def _signed_percent(ratio: float) -> str:
    return "0 %" if ratio == 0.0 else f"{ratio * 100.0:+.0f} %"


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


# -- inputs ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Image:
    """A PNG read from a directory: its file name there and its bytes."""

    name: str
    data: bytes = field(repr=False)

    def data_uri(self) -> str:
        return "data:image/png;base64," + base64.b64encode(self.data).decode("ascii")


@dataclass(frozen=True)
class CalibrationInput:
    directory: Path
    result: dict[str, Any]  # result.json
    machine: str | None  # [machine] name of calibrated.toml
    spectra: tuple[Image, ...]
    design: Image | None  # fid_design.png
    notes: tuple[str, ...]  # what is missing
    kind: str = "calibration"


@dataclass(frozen=True)
class ModesInput:
    directory: Path
    rows: tuple[dict[str, Any], ...]  # modes.csv
    summary: dict[str, Any]  # modes.json
    machine: str | None  # of the datasheet modes.json names, where it can be read
    images: tuple[Image, ...]  # frequency.png, pressure_gain.png (those present)
    notes: tuple[str, ...]
    kind: str = "modes"


@dataclass(frozen=True)
class TuningInput:
    directory: Path
    machine: str | None  # of the datasheet damping.toml names
    datasheet: str  # that datasheet's path
    valve_limit: float
    schedule: tuple[tuple[float, float, float, float], ...]  # damping.toml: (length, zeta, freq ratio, pole ratio)
    gains: tuple[dict[str, Any], ...]  # gains.csv
    baselines: tuple[dict[str, Any], ...] | None  # baselines.csv; None: absent
    tune: dict[str, Any] | None  # tune.json; None: absent
    decay: Image | None  # decay.png
    decay_by_length: tuple[tuple[float | None, Image], ...]  # decay_L{length}m.png, by length
    notes: tuple[str, ...]
    kind: str = "tuning"


Input = CalibrationInput | ModesInput | TuningInput


def identify(directory: str | Path) -> tuple[str, ...]:
    """The KINDS ``directory`` is (one, rarely more); ReportInputError when
    it is none of them, saying what it lacks."""
    d = Path(directory)
    if not d.exists():
        raise ReportInputError(f"{d}: no such directory")
    if not d.is_dir():
        raise ReportInputError(f"{d}: not a directory (give the output directory of grabtwin calibrate, "
                               "modes or tune)")
    kinds = tuple(k for k, names in SIGNATURES.items() if all((d / n).is_file() for n in names))
    if kinds:
        return kinds
    partial = [(k, [n for n in names if not (d / n).is_file()]) for k, names in SIGNATURES.items()
               if any((d / n).is_file() for n in names)]
    if partial:
        kind, lacking = partial[0]
        raise ReportInputError(f"{d}: looks like a {TITLES[kind].lower()} directory ({WRITERS[kind]}) but lacks "
                               f"{', '.join(lacking)}")
    wanted = "; ".join(f"{TITLES[k].lower()} ({WRITERS[k]}): {' and '.join(n)}" for k, n in SIGNATURES.items())
    raise ReportInputError(f"{d}: not a calibration, frequency-map or tuning directory: it lacks the files of "
                           f"each ({wanted})")


def _read_json_object(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ReportInputError(f"{path}: not UTF-8 ({exc})") from None
    except json.JSONDecodeError as exc:
        raise ReportInputError(f"{path}: not JSON: {exc}") from None
    except RecursionError:
        raise ReportInputError(f"{path}: not JSON: nested too deeply") from None
    if not isinstance(doc, dict):
        raise ReportInputError(f"{path}: not a JSON object (got {type(doc).__name__})")
    return doc


def _read_png(path: Path) -> Image:
    data = path.read_bytes()
    if not data.startswith(PNG_SIGNATURE):
        raise ReportInputError(f"{path}: not a PNG image")
    return Image(path.name, data)


def _number(path: Path, line: int, column: str, text: str | None) -> float:
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ReportInputError(f"{path}: line {line}: {column}: {text!r} is not a number") from None


def _flag(path: Path, line: int, column: str, text: str | None) -> bool:
    value = (text or "").strip().lower()
    if value in ("1", "true"):
        return True
    if value in ("0", "false"):
        return False
    raise ReportInputError(f"{path}: line {line}: {column}: {text!r} is not 0 or 1")


def _read_csv(path: Path, columns: Sequence[str], *, text_columns: Sequence[str] = (),
              flag_columns: Sequence[str] = ()) -> tuple[dict[str, Any], ...]:
    """The rows of a CSV file with (at least) ``columns``: numbers, except
    the text and 0/1 flag columns; errors name the file, the line and the column."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            missing = [c for c in columns if c not in header]
            if missing:
                raise ReportInputError(f"{path}: missing column(s) {', '.join(missing)}" +
                                       ("" if header else " (the file is empty)"))
            rows = []
            for raw in reader:
                line = reader.line_num
                if None in raw:
                    raise ReportInputError(f"{path}: line {line}: more fields than the header's {len(header)}")
                row: dict[str, Any] = {}
                for c in columns:
                    text = raw[c]
                    if text is None:
                        raise ReportInputError(f"{path}: line {line}: {c}: missing (fewer fields than the header)")
                    if c in text_columns:
                        if not text.strip():
                            raise ReportInputError(f"{path}: line {line}: {c}: empty")
                        row[c] = text.strip()
                    elif c in flag_columns:
                        row[c] = _flag(path, line, c, text)
                    else:
                        row[c] = _number(path, line, c, text)
                rows.append(row)
    except UnicodeDecodeError as exc:
        raise ReportInputError(f"{path}: not UTF-8 ({exc})") from None
    except csv.Error as exc:
        raise ReportInputError(f"{path}: not CSV: {exc}") from None
    if not rows:
        raise ReportInputError(f"{path}: no rows (only the header)")
    return tuple(rows)


def _machine_of(datasheet: str | Path) -> str | None:
    from grabtwin.io.datasheet import load_datasheet

    return load_datasheet(datasheet).machine.name


def _require(path: Path, doc: Mapping[str, Any], key: str, kinds: type | tuple[type, ...], what: str) -> Any:
    if key not in doc:
        raise ReportInputError(f"{path}: no {key!r} ({what})")
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise ReportInputError(f"{path}: {key}: {value!r:.80} is not {what}")
    return value


def read_calibration_dir(directory: str | Path) -> CalibrationInput:
    """result.json, calibrated.toml's machine name and the plots of a calibration directory."""
    d = Path(directory)
    path = d / "result.json"
    result = _read_json_object(path)
    _require(path, result, "fid", (int, float), "the calibrated FID, a number")
    if result.get("fid_initial") is not None:
        _require(path, result, "fid_initial", (int, float), "the initial FID, a number or null")
    params = _require(path, result, "parameters", dict, "the initial and calibrated parameters, an object")
    for side in ("initial", "calibrated"):
        values = _require(path, params, side, dict, f"parameters.{side}, an object")
        for key, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ReportInputError(f"{path}: parameters.{side}.{key}: {value!r:.80} is not a number")
    factors = result.get("factors", [])
    if not isinstance(factors, list) or not all(
            isinstance(f, dict) and isinstance(f.get("key"), str) and isinstance(f.get("low"), (int, float))
            and isinstance(f.get("high"), (int, float)) for f in factors):
        raise ReportInputError(f"{path}: factors: not a list of {{key, low, high}} objects")
    machine = _machine_of(d / "calibrated.toml")

    notes: list[str] = []
    listed = result.get("outputs", {}).get("plots", []) if isinstance(result.get("outputs"), dict) else []
    listed = [p for p in listed if isinstance(p, str)]
    names = [p for p in listed if p.startswith("spectra")]
    names += sorted(p.name for p in d.glob("spectra*.png") if p.name not in names)
    spectra = []
    for name in names:
        if (d / name).is_file():
            spectra.append(_read_png(d / name))
        else:
            notes.append(f"{name} (listed in result.json) is not in {d}")
    if not spectra:
        notes.append(f"no spectra plot in {d}")
    design = _read_png(d / "fid_design.png") if (d / "fid_design.png").is_file() else None
    if design is None:
        notes.append(f"no design plot (fid_design.png) in {d}")
    return CalibrationInput(d, result, machine, tuple(spectra), design, tuple(notes))


def read_modes_dir(directory: str | Path) -> ModesInput:
    """modes.csv, modes.json and the heat maps of a frequency-map directory."""
    from grabtwin.twin.swing_modes import TABLE_COLUMNS

    d = Path(directory)
    rows = _read_csv(d / "modes.csv", TABLE_COLUMNS, text_columns=("backend", "mode"))
    summary = _read_json_object(d / "modes.json")
    for key in ("backends", "grid", "interpolation_error"):
        if key in summary and summary[key] is not None and not isinstance(summary[key], dict):
            raise ReportInputError(f"{d / 'modes.json'}: {key}: not an object")
    machine = None
    sheet = summary.get("datasheet")
    notes: list[str] = []
    if isinstance(sheet, str) and sheet:
        for candidate in (Path(sheet), d / sheet):
            if candidate.is_file():
                try:
                    machine = _machine_of(candidate)
                except ValueError:
                    machine = None
                break
    images = []
    for name, what in (("frequency.png", "frequency heat map"), ("pressure_gain.png", "pressure-gain heat map")):
        if (d / name).is_file():
            images.append(_read_png(d / name))
        else:
            notes.append(f"no {what} ({name}) in {d}")
    return ModesInput(d, rows, summary, machine, tuple(images), tuple(notes))


_DECAY_NAME = re.compile(r"^decay_L(.+)m\.png$")


def read_tuning_dir(directory: str | Path) -> TuningInput:
    """damping.toml, gains.csv and what else grabtwin tune wrote to a tuning directory."""
    from grabtwin.assist.damping import read_damping_file

    d = Path(directory)
    datasheet, settings = read_damping_file(d / "damping.toml")  # DampingFileError: a ValueError naming the file
    schedule = tuple((g.cable_length_m, g.damping_ratio, g.frequency_ratio, g.pole_ratio) for g in settings.schedule)
    gains = _read_csv(d / "gains.csv", GAINS_COLUMNS, flag_columns=("within_pressures",))
    notes: list[str] = []
    baselines = None
    if (d / "baselines.csv").is_file():
        baselines = _read_csv(d / "baselines.csv", BASELINE_COLUMNS, text_columns=("method",),
                              flag_columns=("within_pressures",))
    else:
        notes.append(f"no robustness table (baselines.csv) in {d}")
    tune = _read_json_object(d / "tune.json") if (d / "tune.json").is_file() else None
    if tune is None:
        notes.append(f"no tune.json in {d}: the cost and the wall time are not recorded")
    decay = _read_png(d / "decay.png") if (d / "decay.png").is_file() else None
    if decay is None:
        notes.append(f"no decay plot (decay.png) in {d}")
    by_length = []
    for p in d.glob("decay_L*m.png"):
        m = _DECAY_NAME.match(p.name)
        if not m:
            continue
        try:
            length: float | None = float(m.group(1))
        except ValueError:
            length = None
        by_length.append((length, _read_png(p)))
    by_length.sort(key=lambda item: (item[0] is None, item[0] or 0.0, item[1].name))
    if not by_length:
        notes.append(f"no decay plot per cable length (decay_L{{length}}m.png) in {d}")
    return TuningInput(d, datasheet.machine.name, datasheet.source, settings.valve_limit, schedule, gains,
                       baselines, tune, decay, tuple(by_length), tuple(notes))


_READERS = {"calibration": read_calibration_dir, "modes": read_modes_dir, "tuning": read_tuning_dir}


def read_directory(directory: str | Path) -> list[Input]:
    """The inputs of one directory: one per kind it is (``identify``)."""
    return [_READERS[kind](directory) for kind in identify(directory)]


# -- rendering ---------------------------------------------------------------------------------

CSS = """
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.3em; border-bottom: 2px solid #336; padding-bottom: 0.15em; margin-top: 2em; }
h3 { font-size: 1.05em; margin-top: 1.4em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.55em; text-align: left; vertical-align: top; }
th { background: #eef0f6; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
table.meta th { background: none; border: none; padding-left: 0; }
table.meta td { border: none; }
.bad { color: #a00; font-weight: bold; }
.note { color: #555; font-size: 0.9em; }
.missing { color: #8a4b00; font-style: italic; }
.warning { color: #a00; }
.fid { font-size: 1.15em; }
figure { margin: 1em 0; }
.figures { display: flex; flex-wrap: wrap; gap: 0 1.5em; align-items: flex-start; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
code { font-size: 0.92em; }
pre { background: #f6f6f6; padding: 0.5em; white-space: pre-wrap; font-size: 0.85em; }
@media print { h2 { page-break-before: always; } figure { page-break-inside: avoid; } }
""".strip()


def _table(head: Sequence[str], rows: Iterable[Sequence[tuple[str, str]]], *, cls: str = "data") -> str:
    """A table: ``head`` texts (escaped here), rows of (html, css class) cells (the html already escaped)."""
    heads = "".join(f"<th>{_esc(h)}</th>" for h in head)
    out = [f'<table class="{_esc(cls)}">', f"<thead><tr>{heads}</tr></thead>", "<tbody>"]
    for row in rows:
        cells = "".join(f'<td class="{c}">{h}</td>' if c else f"<td>{h}</td>" for h, c in row)
        out.append(f"<tr>{cells}</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _num(text: str) -> tuple[str, str]:
    return _esc(text), "num"


def _txt(text: Any) -> tuple[str, str]:
    return _esc(text), ""


def _figure(image: Image, caption: str) -> str:
    return (f'<figure><img src="{image.data_uri()}" alt="{_esc(image.name)}">'
            f"<figcaption>{_esc(caption)}</figcaption></figure>")


def _notes(notes: Sequence[str]) -> str:
    return "\n".join(f'<p class="missing">{_esc(n)}</p>' for n in notes)


def _meta(items: Sequence[tuple[str, str]]) -> str:
    """A two-column key/value table; values are html (escaped by the caller)."""
    rows = "".join(f"<tr><th>{_esc(k)}</th><td>{v}</td></tr>" for k, v in items)
    return f'<table class="meta"><tbody>{rows}</tbody></table>'


def _fmt_s(value: Any) -> str:
    return f"{value:.1f} s" if isinstance(value, (int, float)) and not isinstance(value, bool) else NOT_RECORDED


def _hz_with_error(f: Any, ref: float) -> str:
    if not isinstance(f, (int, float)):
        return "-"
    return f"{f:.4f} ({(f / ref - 1.0) * 100.0:+.1f} %)" if ref else f"{f:.4f}"


def calibration_section(inp: CalibrationInput, anchor: str) -> str:
    r = inp.result
    fid0, fid = r.get("fid_initial"), r["fid"]
    timing = r.get("timing") if isinstance(r.get("timing"), dict) else {}
    settings = r.get("settings") if isinstance(r.get("settings"), dict) else {}
    best = r.get("best_run") if isinstance(r.get("best_run"), dict) else {}
    parts = [f'<section id="{_esc(anchor)}">', f"<h2>{TITLES['calibration']}: <code>{_esc(inp.directory)}</code></h2>"]
    gain = "" if fid0 is None else f" ({fid - fid0:+.4f})"
    parts.append(f'<p class="fid">FID before: <strong class="fid-before">{_esc(format_fid(fid0))}</strong> '
                 f'(datasheet) &rarr; after: <strong class="fid-after">{_esc(format_fid(fid))}</strong> '
                 f"(calibrated){_esc(gain)}</p>")
    logs = settings.get("logs")
    meta = [
        ("machine", _esc(inp.machine or NOT_RECORDED)),
        ("datasheet", _esc(settings.get("datasheet", NOT_RECORDED))),
        ("logs", _esc(", ".join(map(str, logs)) if isinstance(logs, list) and logs else NOT_RECORDED)),
        ("replay", _esc(" / ".join(f"{k} {settings[k]}" for k in ("backend", "hydraulics") if k in settings)
                        or NOT_RECORDED)),
        ("runs", _esc(f"{r.get('runs', NOT_RECORDED)} ({r.get('runs_failed', NOT_RECORDED)} failed); design "
                      f"{settings.get('design', NOT_RECORDED)}, refiner {settings.get('refiner', NOT_RECORDED)}")),
        ("best run", _esc(f"{best.get('phase', NOT_RECORDED)} run {best.get('run_index', NOT_RECORDED)}"
                          if best else NOT_RECORDED)),
        ("wall time", _esc(_fmt_s(timing.get("wall_s")))),
    ]
    parts.append(_meta(meta))

    per_log = r.get("fid_per_log")
    if isinstance(per_log, list) and len(per_log) > 1:
        parts.append("<h3>FID per log</h3>")
        parts.append(_table(["log", "FID before", "FID after"],
                            ([_txt(d.get("log", "?")), _num(format_fid(d.get("fid_initial"))),
                              _num(format_fid(d.get("fid")))] for d in per_log if isinstance(d, dict)),
                            cls="data fid-per-log"))

    # The parameters.
    initial, calibrated = r["parameters"]["initial"], r["parameters"]["calibrated"]
    bounds = {b.get("key"): b.get("side") for b in r.get("at_bounds", []) if isinstance(b, dict)}
    factors = {f["key"]: f for f in r.get("factors", [])}
    keys = list(factors) + [k for k in calibrated if k not in factors]
    rows = []
    for key in keys:
        a, b = initial.get(key), calibrated.get(key)
        f = factors.get(key)
        band = "-" if f is None else f"[{f['low']:.4g}, {f['high']:.4g}]" + (" log" if f.get("log_scale") else "")
        # A factor with a start: the datasheet leaves the key out, there is
        # no datasheet value to change from.
        started = f is not None and f.get("start") is not None
        change = f"{(b / a - 1.0) * 100.0:+.1f} %" if a and b is not None and not started else "-"
        if key in bounds:
            note = (f"at the {bounds[key]} bound: the best value may lie outside the band "
                    "(widen it with --factors)")
            note_cell = (_esc(note), "bad")
        elif started:
            note_cell = _txt(f"not in the datasheet; searched from {format_value(a, 6)}")
        else:
            note_cell = _txt("")
        rows.append([(f"<code>{_esc(key)}</code>", ""), _txt("-") if started else _num(format_value(a, 6)),
                     _num(format_value(b, 6)), _num(change), _num(band), note_cell])
    parts.append("<h3>Calibrated parameters</h3>")
    parts.append(_table(["parameter", "datasheet", "calibrated", "change", "band", "note"], rows,
                        cls="data parameters"))
    dropped = settings.get("dropped_factors")
    if isinstance(dropped, list) and dropped:
        parts.append(f'<p class="note">{len(dropped)} factor(s) stayed at the datasheet value (they cannot change '
                     f"the fidelity with hydraulics {_esc(settings.get('hydraulics', '?'))}): "
                     f"{_esc(', '.join(map(str, dropped)))}</p>")

    components = r.get("components")
    if isinstance(components, list) and components:
        several = len({c.get("log") for c in components if isinstance(c, dict)}) > 1
        rows = []
        for c in components:
            if not isinstance(c, dict) or not isinstance(c.get("f_real_hz"), (int, float)):
                continue
            ref = float(c["f_real_hz"])
            rows.append(([_txt(c.get("log", "?"))] if several else [])
                        + [_txt(c.get("signal", "?")), _num(f"{ref:.4f}"),
                           _num(_hz_with_error(c.get("f_sim_initial_hz"), ref)),
                           _num(_hz_with_error(c.get("f_sim_hz"), ref)),
                           _num(format_value(c.get("weight"), 3))])
        parts.append("<h3>Swing frequencies: recorded and simulated</h3>")
        parts.append(_table((["log"] if several else []) + ["signal", "recorded [Hz]", "datasheet [Hz]",
                                                             "calibrated [Hz]", "weight"], rows,
                            cls="data components"))

    swing = r.get("swing")
    if isinstance(swing, list) and swing:
        several = len({w.get("log") for w in swing if isinstance(w, dict)}) > 1
        rows = []
        for w in swing:
            if not isinstance(w, dict):
                continue
            real = w.get("pressure_per_m_real")
            rows.append(([_txt(w.get("log", "?"))] if several else [])
                        + [_txt(f"{w.get('direction', '?')} ({w.get('source', '?')})"),
                           _num(format_value(w.get("zeta_real"), 3)), _num(format_value(w.get("zeta_sim_initial"), 3)),
                           _num(format_value(w.get("zeta_sim"), 3)), _num(format_value(w.get("zeta_sim_at_rest"), 3)),
                           _num(_bar_per_m(real, None)), _num(_bar_per_m(w.get("pressure_per_m_sim_initial"), real)),
                           _num(_bar_per_m(w.get("pressure_per_m_sim"), real))])
        parts.append("<h3>Swing decay and pressure per metre of swing: recorded and simulated</h3>")
        parts.append(_table((["log"] if several else []) + [
            "swing", "damping ratio recorded", "datasheet", "calibrated", "calibrated, held at rest",
            "pressure per m recorded [bar/m]", "datasheet", "calibrated"], rows, cls="data swing"))
        parts.append('<p class="note">Held at rest: the calibrated twin replayed with its slew and luff held '
                     "where they stand over the analysed segment, so the decay is its own; the replay beside it "
                     "follows the recorded carriage's small turns there, which carry the real swing's decay "
                     "into the twin (BENCHMARKS.md, \"The swing at rest\").</p>")

    parts.append("<h3>Spectra</h3>")
    for image in inp.spectra:
        parts.append(_figure(image, f"{image.name}: amplitude spectra, recorded, datasheet and calibrated"))
    if inp.design is not None:
        parts.append("<h3>FID over the design</h3>")
        parts.append(_figure(inp.design, f"{inp.design.name}: the FID of every run"))
    parts.append(_notes(inp.notes))
    parts.append("</section>")
    return "\n".join(parts)


def _bar_per_m(value: Any, reference: Any) -> str:
    """A pressure gain in bar/m, with its ratio to the recorded one."""
    if not isinstance(value, (int, float)):
        return "-"
    ratio = f" (×{value / reference:.2f})" if isinstance(reference, (int, float)) and reference else ""
    return f"{value / 1e5:.1f}{ratio}"


def _middle(values: Sequence[float]) -> float:
    """The grid value nearest the middle of the range (the lower one of a tie)."""
    mid = 0.5 * (min(values) + max(values))
    return min(sorted(values), key=lambda v: abs(v - mid))


def _at(where: Any) -> str:
    if not isinstance(where, dict):
        return ""
    length, luff = where.get("cable_length_m"), where.get("luff_angle_rad")
    bits = []
    if isinstance(length, (int, float)):
        bits.append(f"{length:.3g} m")
    if isinstance(luff, (int, float)):
        bits.append(f"{math.degrees(luff):.3g}°")
    return f" ({', '.join(bits)})" if bits else ""


def _deviation(where: Any) -> str:
    if isinstance(where, dict) and isinstance(where.get("max"), (int, float)):
        return f"{where['max']:+.2e}{_at(where)}"
    return NOT_RECORDED


def modes_section(inp: ModesInput, anchor: str) -> str:
    s = inp.summary
    backends = list(dict.fromkeys(r["backend"] for r in inp.rows))
    lengths = sorted({r["cable_length"] for r in inp.rows})
    luffs = sorted({r["luff_angle"] for r in inp.rows})
    parts = [f'<section id="{_esc(anchor)}">', f"<h2>{TITLES['modes']}: <code>{_esc(inp.directory)}</code></h2>"]
    walls = s.get("backends") if isinstance(s.get("backends"), dict) else {}
    meta = [
        ("machine", _esc(inp.machine or NOT_RECORDED)),
        ("datasheet", _esc(s.get("datasheet", NOT_RECORDED))),
        ("grid", _esc(f"{len(lengths)} cable lengths {min(lengths):.3g}–{max(lengths):.3g} m × {len(luffs)} luff "
                      f"angles {math.degrees(min(luffs)):.3g}–{math.degrees(max(luffs)):.3g}°")),
        ("engines", _esc(", ".join(backends))),
        ("hydraulics", _esc(s.get("hydraulics", NOT_RECORDED))),
        ("wall time", _esc("; ".join(f"{b} {_fmt_s(v.get('wall_s') if isinstance(v, dict) else None)}"
                                     for b, v in walls.items()) or NOT_RECORDED)),
    ]
    parts.append(_meta(meta))

    luff = _middle(luffs)
    luff_deg = math.degrees(luff)
    exact_middle = math.isclose(luff, 0.5 * (min(luffs) + max(luffs)), rel_tol=0.0, abs_tol=1e-9)
    how = "the middle of the grid" if exact_middle else \
        f"the grid angle nearest the middle of {math.degrees(min(luffs)):.3g}–{math.degrees(max(luffs)):.3g}°"
    parts.append(f"<h3>First swing frequencies at luff {_esc(f'{luff_deg:.3g}')}° ({_esc(how)})</h3>")
    table: dict[tuple[str, float, str], dict[str, Any]] = {}
    for r in inp.rows:
        if math.isclose(r["luff_angle"], luff, rel_tol=0.0, abs_tol=1e-12):
            table[(r["backend"], r["cable_length"], r["mode"])] = r
    head = ["cable length [m]"] + [f"{b}: {m} [Hz]" if len(backends) > 1 else f"{m} [Hz]"
                                   for b in backends for m in FIRST_MODES]
    head += ["period " + (f"{backends[0]}: " if len(backends) > 1 else "") + "tangential_1 [s]"]
    rows = []
    for length in lengths:
        cells = [_num(format_value(length, 4))]
        for b in backends:
            for m in FIRST_MODES:
                r = table.get((b, length, m))
                cells.append(_num("-" if r is None else f"{r['freq_hz']:.4f}"))
        r = table.get((backends[0], length, "tangential_1"))
        cells.append(_num("-" if r is None or not r["freq_hz"] else f"{1.0 / r['freq_hz']:.2f}"))
        rows.append(cells)
    parts.append(_table(head, rows, cls="data first-modes"))

    parts.append("<h3>Deviations</h3>")
    parts.append(f'<p class="note">Largest deviation over the grid, signed, and where: '
                 f'{_esc(s.get("deviations", "definition " + NOT_RECORDED))}. The interpolation error is the '
                 "map's own between its grid points (the largest at the cell centres, against the linear "
                 "model).</p>")
    from_json = [(b, v) for b, v in walls.items() if isinstance(v, dict)]
    modes = list(dict.fromkeys(r["mode"] for r in inp.rows))
    interp = s.get("interpolation_error") if isinstance(s.get("interpolation_error"), dict) else None
    rows = []
    for m in modes:
        for b, v in from_json:
            dev = v.get("linear_vs_free_swing", {}).get(m, {}) if isinstance(v.get("linear_vs_free_swing"), dict) \
                else {}
            gain_key = next((q for q in dev if q not in ("freq_hz", "damping_ratio")), None)
            ie = interp.get(m, {}).get("freq_hz") if interp and isinstance(interp.get(m), dict) else None
            rows.append([_txt(m), _txt(b), _num(_deviation(dev.get("freq_hz"))),
                         _num(_deviation(dev.get("damping_ratio"))),
                         _num(_deviation(dev.get(gain_key)) if gain_key else NOT_RECORDED),
                         _num(f"{ie:.2e}" if isinstance(ie, (int, float)) else NOT_RECORDED)])
    if rows:
        parts.append(_table(["mode", "engine", "frequency, linear vs free swing", "damping ratio (absolute)",
                             "pressure gain", "interpolation error, frequency (relative)"], rows,
                            cls="data deviations"))
    else:
        parts.append(_notes([f"no deviations in {inp.directory / 'modes.json'}"]))
    extra = []
    for b, v in from_json:
        cross = v.get("cross_plane_gain_max")
        extra.append(f"{b}: largest cross-plane pressure gain "
                     + (f"{cross:.2e} of the in-plane one" if isinstance(cross, (int, float)) else NOT_RECORDED))
    engines = s.get("engines")
    if isinstance(engines, dict) and isinstance(engines.get("max_deviation"), dict):
        pair = " vs ".join(map(str, engines.get("pair", [])))
        worst = "; ".join(f"{m} {_deviation(q.get('freq_hz'))}" for m, q in engines["max_deviation"].items()
                          if isinstance(q, dict))
        extra.append(f"engines {pair}: frequencies differ by at most {worst}")
    parts.extend(f'<p class="note">{_esc(e)}</p>' for e in extra)

    parts.append("<h3>Heat maps</h3>")
    captions = {"frequency.png": "swing frequency over cable length × luff angle, per mode",
                "pressure_gain.png": "pressure per metre of grab swing, per mode"}
    if inp.images:
        parts.append('<div class="figures">')
        parts.extend(_figure(image, f"{image.name}: {captions.get(image.name, '')}") for image in inp.images)
        parts.append("</div>")
    parts.append(_notes(inp.notes))
    parts.append("</section>")
    return "\n".join(parts)


def _method_key(method: str) -> tuple[int, str]:
    return (METHOD_ORDER.index(method), "") if method in METHOD_ORDER else (len(METHOD_ORDER), method)


def _gains_mismatch(inp: TuningInput) -> list[str]:
    """Where gains.csv and damping.toml disagree (damping.toml is what the controller reads)."""
    schedule = {round(g[0], 9): g for g in inp.schedule}
    out = []
    for row in inp.gains:
        g = schedule.get(round(row["cable_length"], 9))
        if g is None:
            out.append(f"{row['cable_length']:g} m is in gains.csv but not in damping.toml")
            continue
        for k, key in enumerate(("damping_ratio", "frequency_ratio", "pole_ratio"), start=1):
            if not math.isclose(row[key], g[k], rel_tol=GAINS_TOLERANCE, abs_tol=1e-12):
                out.append(f"{row['cable_length']:g} m: {key} {row[key]:.6g} in gains.csv, {g[k]:.6g} in "
                           "damping.toml")
    lengths = {round(r["cable_length"], 9) for r in inp.gains}
    out += [f"{g[0]:g} m is in damping.toml but not in gains.csv" for k, g in schedule.items() if k not in lengths]
    return out


def _yes_no(flag: bool) -> tuple[str, str]:
    return ("yes", "") if flag else ("NO", "bad")


def tuning_section(inp: TuningInput, anchor: str) -> str:
    parts = [f'<section id="{_esc(anchor)}">', f"<h2>{TITLES['tuning']}: <code>{_esc(inp.directory)}</code></h2>"]
    tune = inp.tune or {}
    cost = tune.get("cost")
    wall = tune.get("wall_s", tune.get("wall_time_s"))
    if cost is None:
        cost_html = _esc(NOT_RECORDED)
    elif isinstance(cost, str):
        cost_html = _esc(cost)
    else:
        cost_html = f"<code>{_esc(json.dumps(cost))}</code>"
    meta = [
        ("machine", _esc(inp.machine or NOT_RECORDED)),
        ("datasheet", _esc(inp.datasheet)),
        ("controller", f"{_esc(inp.directory / 'damping.toml')} (valve limit {_esc(format_value(inp.valve_limit))})"),
        ("cost", cost_html),
        ("wall time", _esc(_fmt_s(wall))),
    ]
    parts.append(_meta(meta))
    others = {k: v for k, v in tune.items() if k not in ("cost", "wall_s", "wall_time_s")}
    if others:
        parts.append("<h3>Recorded in tune.json</h3>")
        parts.append(_meta([(k, f"<code>{_esc(_short_json(v))}</code>") for k, v in others.items()]))

    parts.append("<h3>Gains over cable length</h3>")
    rows = []
    for g in sorted(inp.gains, key=lambda r: r["cable_length"]):
        rows.append([_num(format_value(g["cable_length"])), _num(format_value(g["damping_ratio"])),
                     _num(format_value(g["frequency_ratio"])), _num(format_value(g["pole_ratio"])),
                     _num(format_value(g["cost"])), _num(format_percent(g["residual_ratio"])),
                     _num(f"{g['end_error_deg']:+.3f}"), _num(f"{g['added_periods']:+.2f}"),
                     _yes_no(g["within_pressures"])])
    parts.append(_table(["cable length [m]", "damping ratio ζ", "frequency ratio W/w", "pole ratio a/w", "cost",
                         "residual [% of uncontrolled]", "end error [deg]", "added [periods]", "pressures clear"],
                        rows, cls="data gains"))
    parts.append('<p class="note">ζ: damping ratio of the closed-loop swing pair, W/w: its frequency over the '
                 "swing's, a/w: how fast the controller gives back the slew it added "
                 "(grabtwin.assist.damping); between the lengths the gains are interpolated, beyond them held.</p>")
    mismatch = _gains_mismatch(inp)
    if mismatch:
        parts.append('<p class="warning">gains.csv and damping.toml (what the controller reads) differ: '
                     f"{_esc('; '.join(mismatch))}</p>")

    parts.append("<h3>Decay of the swing</h3>")
    figures = []
    if inp.decay is not None:
        figures.append(_figure(inp.decay, f"{inp.decay.name}: the swing after the slew, with and without control"))
    for length, image in inp.decay_by_length:
        label = f"cable {length:g} m" if length is not None else "cable length unknown"
        figures.append(_figure(image, f"{image.name}: {label}"))
    if figures:
        parts.append('<div class="figures">' + "\n".join(figures) + "</div>")

    parts.append("<h3>Robustness</h3>")
    if inp.baselines is not None:
        rows_sorted = sorted(inp.baselines, key=lambda r: (r["cable_length"], _method_key(r["method"]),
                                                           abs(r["frequency_error"]), r["frequency_error"]))
        errors = sorted({r["frequency_error"] for r in inp.baselines})
        groups: dict[tuple[float, str], dict[float, dict[str, Any]]] = {}
        for r in rows_sorted:
            groups.setdefault((r["cable_length"], r["method"]), {})[r["frequency_error"]] = r
        parts.append('<p class="note">Residual swing 10 s after the slew stops, as a share of the uncontrolled '
                     "one, with the controller's swing frequency right and off by the error given (the cable "
                     "length told wrong).</p>")
        pivot = []
        for (length, method), by_error in groups.items():
            pivot.append([_num(format_value(length)), _txt(method)]
                         + [_num(format_percent(by_error[e]["residual_ratio"])) if e in by_error else _num("-")
                            for e in errors]
                         + [_yes_no(all(r["within_pressures"] for r in by_error.values()))])
        parts.append(_table(["cable length [m]", "method"] + [f"residual at {_signed_percent(e)}" for e in errors]
                            + ["pressures clear (all)"], pivot, cls="data robustness-summary"))
        parts.append(f"<h3>Every run ({_esc(inp.directory / 'baselines.csv')})</h3>")
        rows = []
        for r in rows_sorted:
            rows.append([_num(format_value(r["cable_length"])), _txt(r["method"]),
                         _num(_signed_percent(r["frequency_error"])), _num(format_percent(r["residual_ratio"])),
                         _num(format_value(r["residual_amplitude_m"], 3)), _num(f"{r['added_time_s']:+.2f}"),
                         _num(f"{r['added_periods']:+.2f}"), _num(f"{r['end_error_deg']:+.3f}"),
                         _num(f"{r['overshoot_deg']:.3f}"), _yes_no(r["within_pressures"]),
                         _num(f"{r['valve_min']:+.2f} … {r['valve_max']:+.2f}")])
        parts.append(_table(["cable length [m]", "method", "frequency error", "residual [% of uncontrolled]",
                             "residual [m]", "added slew time [s]", "added [periods]", "end error [deg]",
                             "overshoot [deg]", "pressures clear", "valve range"], rows, cls="data robustness"))
    parts.append(_notes(inp.notes))
    parts.append("</section>")
    return "\n".join(parts)


def _short_json(value: Any, limit: int = 300) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


_SECTIONS = {"calibration": calibration_section, "modes": modes_section, "tuning": tuning_section}


def grabtwin_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("grabtwin")
    except PackageNotFoundError:
        return "unknown"


def render_report(inputs: Sequence[Input], *, generated: _dt.datetime, version: str) -> str:
    """The whole HTML document for the parsed inputs (in the order given)."""
    if not inputs:
        raise ReportInputError("no directories to report on")
    names = list(dict.fromkeys(i.machine for i in inputs if i.machine))
    machine = " / ".join(names) if names else NOT_RECORDED
    anchors = [f"s{k + 1}-{i.kind}" for k, i in enumerate(inputs)]
    made_from = "".join(
        f'<li><a href="#{a}">{_esc(TITLES[i.kind])}</a>: <code>{_esc(i.directory.resolve())}</code></li>'
        for a, i in zip(anchors, inputs))
    head = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>Commissioning report: {_esc(machine)}</title>",
        f"<style>\n{CSS}\n</style>",
        "</head>",
        "<body>",
        "<header>",
        f"<h1>Commissioning report: {_esc(machine)}</h1>",
        _meta([("machine", _esc(machine)),
               ("generated", _esc(generated.strftime("%Y-%m-%d %H:%M %Z").strip())),
               ("grabtwin", _esc(version)),
               ("made from", f"<ul>{made_from}</ul>")]),
    ]
    if len(names) > 1:
        head.append('<p class="warning">The directories are of different machines (their datasheets name '
                    f"{_esc(' and '.join(repr(n) for n in names))}).</p>")
    missing = [i for i in inputs if not i.machine]
    if missing and names:
        head.append('<p class="note">machine name not recorded for: '
                    f"{_esc(', '.join(str(i.directory) for i in missing))}</p>")
    head.append("</header>")
    body = [_SECTIONS[i.kind](i, a) for a, i in zip(anchors, inputs)]
    tail = [f'<footer><p class="note">Written by grabtwin {_esc(version)} (grabtwin report); self-contained: '
            "no network, no scripts.</p></footer>", "</body>", "</html>", ""]
    return "\n".join(head + body + tail)


@dataclass(frozen=True)
class ReportResult:
    path: Path
    sections: tuple[tuple[str, Path], ...]  # (kind, directory) in the report's order
    size_bytes: int


def build_report(directories: Sequence[str | Path], *,
                 generated: _dt.datetime | None = None) -> tuple[str, list[Input]]:
    """The HTML of the report on ``directories`` and the inputs read from them."""
    if not directories:
        raise ReportInputError("no directories given")
    seen: dict[Path, str | Path] = {}
    inputs: list[Input] = []
    for d in directories:
        key = Path(d).resolve()
        if key in seen:
            raise ReportInputError(f"{d}: given twice (as {seen[key]})")
        seen[key] = d
        inputs.extend(read_directory(d))
    when = generated or _dt.datetime.now().astimezone()
    return render_report(inputs, generated=when, version=grabtwin_version()), inputs


def write_report(directories: Sequence[str | Path], out: str | Path, *,
                 generated: _dt.datetime | None = None) -> ReportResult:
    """Read the directories and write the report to ``out`` (an HTML file)."""
    out = Path(out)
    if out.is_dir():
        raise ReportInputError(f"{out}: is a directory (give the report's file name, e.g. report.html)")
    text, inputs = build_report(directories, generated=generated)
    out.parent.mkdir(parents=True, exist_ok=True)
    data = text.encode("utf-8")
    out.write_bytes(data)
    return ReportResult(out, tuple((i.kind, i.directory) for i in inputs), len(data))
