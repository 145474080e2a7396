"""Outputs of a calibration: result.json, calibrated.toml, the frequency table and the plots.

Everything here works from what the calibration recorded (the run store's
records, their FID components) plus, for the spectra plots only, the
simulated logs of the initial and the calibrated datasheet, so a report can
be rebuilt from a finished store without rerunning the design.

Component weights in the result and the table are each component's share of
the *combined* FID (a log's own weights divided by the number of logs, see
grabtwin.calibrate.objective), so they sum to 1 over the whole table.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from grabtwin.calibrate.factors import Factor
from grabtwin.calibrate.store import RunRecord
from grabtwin.io.datasheet import Datasheet, save_datasheet, with_values
from grabtwin.twin.replay import hold_at_rest

__all__ = [
    "FrequencyRow",
    "SwingRow",
    "at_bounds",
    "format_parameters",
    "format_swing_table",
    "format_table",
    "frequency_rows",
    "plot_design",
    "plot_spectra",
    "summary_text",
    "swing_rows",
    "write_calibrated_datasheet",
    "write_outputs",
    "write_result",
]

# A calibrated value within this fraction of its range from an end is
# reported as "at the bound": the optimum may lie outside the range.
BOUND_FRACTION = 0.01


@dataclass(frozen=True)
class FrequencyRow:
    log: str
    signal: str
    f_real_hz: float
    f_sim_initial_hz: float | None  # None: no simulated partner (or the initial run failed)
    f_sim_hz: float | None  # calibrated
    weight: float  # share of the combined FID


def _logs(components: Any) -> list[dict[str, Any]]:
    if not isinstance(components, Mapping) or "logs" not in components:
        raise ValueError(f"not the objective's components document (no 'logs'): {components!r:.200}")
    return list(components["logs"])


def frequency_rows(calibrated: Any, initial: Any | None) -> list[FrequencyRow]:
    """One row per recorded component: recorded, initial and calibrated simulated frequency.

    ``calibrated``/``initial``: components documents of ReplayObjective
    (``initial`` None when the ballpark run failed). The recorded components
    and their order depend on the recording only, so the two documents pair
    up match by match.
    """
    cal_logs = _logs(calibrated)
    ini_logs = _logs(initial) if initial is not None else [None] * len(cal_logs)
    n_logs = len(cal_logs)
    rows: list[FrequencyRow] = []
    for cal, ini in zip(cal_logs, ini_logs):
        ini_matches = ini["matches"] if ini is not None else [None] * len(cal["matches"])
        for m, mi in zip(cal["matches"], ini_matches):
            rows.append(
                FrequencyRow(
                    log=cal["log"],
                    signal=m["signal"],
                    f_real_hz=float(m["f_real_hz"]),
                    f_sim_initial_hz=None if mi is None else mi["f_sim_hz"],
                    f_sim_hz=m["f_sim_hz"],
                    weight=float(m["weight"]) / n_logs,
                )
            )
    return rows


@dataclass(frozen=True)
class SwingRow:
    """One swing direction of one log: recorded, initial and calibrated (grabtwin.calibrate.swing_fidelity)."""

    log: str
    direction: str
    source: str
    f_real_hz: float
    f_sim_hz: float | None
    zeta_real: float | None
    zeta_sim_initial: float | None
    zeta_sim: float | None
    pressure_signal: str
    pressure_per_m_real: float | None  # [Pa/m]
    pressure_per_m_sim_initial: float | None
    pressure_per_m_sim: float | None
    # The calibrated twin's own decay: replayed with the slew and luff held
    # at rest over the segment (grabtwin.twin.replay.hold_at_rest), where
    # zeta_sim is partly the recorded carriage's motion followed.
    zeta_sim_at_rest: float | None = None


def swing_rows(calibrated: Any, initial: Any | None,
               at_rest: Mapping[tuple[str, str], float | None] | None = None) -> list[SwingRow]:
    """One row per swing direction a recorded log shows, from the objective's components documents;
    ``at_rest``: (log, direction) -> the calibrated twin's damping ratio held at rest."""
    from grabtwin.calibrate.swing_fidelity import DIRECTIONS

    cal_logs = _logs(calibrated)
    ini_logs = _logs(initial) if initial is not None else [None] * len(cal_logs)
    rows = []
    for cal, ini in zip(cal_logs, ini_logs):
        swing = cal.get("swing", {})
        for d, c in sorted(swing.items(), key=lambda kv: list(DIRECTIONS).index(kv[0])):
            i = {} if ini is None else ini.get("swing", {}).get(d, {})
            rows.append(SwingRow(
                log=cal["log"], direction=d, source=c["source"], f_real_hz=c["f_real_hz"], f_sim_hz=c["f_sim_hz"],
                zeta_real=c["zeta_real"], zeta_sim_initial=i.get("zeta_sim"), zeta_sim=c["zeta_sim"],
                pressure_signal=c["pressure_signal"], pressure_per_m_real=c["pressure_per_m_real"],
                pressure_per_m_sim_initial=i.get("pressure_per_m_sim"), pressure_per_m_sim=c["pressure_per_m_sim"],
                zeta_sim_at_rest=None if at_rest is None else at_rest.get((cal["log"], d)),
            ))
    return rows


def _fmt_zeta(z: float | None) -> str:
    return "-" if z is None else f"{z:.4f}"


def _fmt_gain(g: float | None, ref: float | None) -> str:
    """A simulated pressure gain in bar/m, with its ratio to the recorded one."""
    if g is None:
        return "-"
    return f"{g / 1e5:.1f}" + ("" if not ref else f" (x{g / ref:.2f})")


def format_swing_table(rows: Sequence[SwingRow]) -> str:
    """The swing's decay and pressure gain as fixed-width text (one line per log and direction)."""
    several = len({r.log for r in rows}) > 1
    head = (["log"] if several else []) + ["swing", "zeta real", "zeta sim initial", "zeta sim calibrated",
                                            "at rest", "pressure per m real [bar/m]", "sim initial",
                                            "sim calibrated"]
    body = [
        ([r.log] if several else [])
        + [f"{r.direction} ({r.source})", _fmt_zeta(r.zeta_real), _fmt_zeta(r.zeta_sim_initial), _fmt_zeta(r.zeta_sim),
           _fmt_zeta(r.zeta_sim_at_rest),
           "-" if r.pressure_per_m_real is None else f"{r.pressure_per_m_real / 1e5:.1f} ({r.pressure_signal})",
           _fmt_gain(r.pressure_per_m_sim_initial, r.pressure_per_m_real),
           _fmt_gain(r.pressure_per_m_sim, r.pressure_per_m_real)]
        for r in rows
    ]
    widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(head, widths)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in body]
    return "\n".join(lines)


def _mean_over_logs(components: Any | None, key: str) -> float | None:
    """A per-log figure of a components document averaged over the logs that have it."""
    if components is None:
        return None
    values = [d[key] for d in _logs(components) if d.get(key) is not None]
    return math.fsum(values) / len(values) if values else None


def _fmt_hz(f: float | None) -> str:
    return "-" if f is None else f"{f:.4f}"


def _fmt_err(f: float | None, ref: float) -> str:
    return "" if f is None else f"({(f / ref - 1.0) * 100.0:+.1f} %)"


def format_table(rows: Sequence[FrequencyRow]) -> str:
    """The frequency table as fixed-width text (one line per component)."""
    several = len({r.log for r in rows}) > 1
    head = (["log"] if several else []) + ["signal", "f_real [Hz]", "f_sim initial [Hz]", "f_sim calibrated [Hz]", "weight"]
    body = []
    for r in rows:
        body.append(
            ([r.log] if several else [])
            + [
                r.signal,
                _fmt_hz(r.f_real_hz),
                f"{_fmt_hz(r.f_sim_initial_hz)} {_fmt_err(r.f_sim_initial_hz, r.f_real_hz)}".strip(),
                f"{_fmt_hz(r.f_sim_hz)} {_fmt_err(r.f_sim_hz, r.f_real_hz)}".strip(),
                f"{r.weight:.3f}",
            ]
        )
    widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(head, widths)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in body]
    return "\n".join(lines)


def at_bounds(factors: Sequence[Factor], parameters: Mapping[str, float]) -> list[tuple[Factor, str]]:
    """Factors whose calibrated value sits at an end of its range: (factor, 'low' | 'high')."""
    out = []
    for f in factors:
        u = f.to_unit(parameters[f.key])
        if u <= BOUND_FRACTION:
            out.append((f, "low"))
        elif u >= 1.0 - BOUND_FRACTION:
            out.append((f, "high"))
    return out


def format_parameters(factors: Sequence[Factor], initial: Mapping[str, float], calibrated: Mapping[str, float]) -> str:
    bounds = {f.key: side for f, side in at_bounds(factors, calibrated)}
    head = ["factor", "initial", "calibrated", "ratio", "range"]
    body = []
    started = False
    for f in factors:
        a, b = float(initial[f.key]), float(calibrated[f.key])
        # A factor with a start is on a key the datasheet leaves out: its
        # initial value is where the search began, no ballpark to compare.
        ratio = f"{b / a:.3f}" if a != 0.0 and f.start is None else "-"
        note = f"[{f.low:.4g}, {f.high:.4g}]" + (f"  AT {bounds[f.key].upper()} BOUND" if f.key in bounds else "")
        body.append([f.key, f"{a:.6g}" + ("*" if f.start is not None else ""), f"{b:.6g}", ratio, note])
        started |= f.start is not None
    widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in [head, *body]]
    if started:
        lines.append("* the datasheet leaves this key out: where the search started (the factor's if_absent start)")
    return "\n".join(lines)


def write_calibrated_datasheet(path: str | Path, datasheet: Datasheet, parameters: Mapping[str, float]) -> Datasheet:
    """The ballpark datasheet with the calibrated values, saved in the datasheet format."""
    calibrated = with_values(datasheet, dict(parameters))
    save_datasheet(calibrated, path)
    return calibrated


def write_result(path: str | Path, result: Mapping[str, Any]) -> None:
    """result.json; strict JSON (a NaN/inf would be a bug upstream, so it raises)."""
    text = json.dumps(result, indent=2, allow_nan=False)
    Path(path).write_text(text + "\n", encoding="utf-8")


# --- plots ----------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only; never needs a display
    import matplotlib.pyplot as plt

    return plt


_SIGNAL_UNIT = {"slew_dp": ("bar", 1e-5), "luff_piston": ("bar", 1e-5), "luff_rod": ("bar", 1e-5),
                "grab_tangential": ("m", 1.0), "grab_radial": ("m", 1.0)}


def plot_spectra(
    path: str | Path,
    title: str,
    segment: tuple[float, float],
    signals: Sequence[str],
    recorded_columns: Mapping[str, Any],
    simulated: Mapping[str, Mapping[str, Any] | None],
    matches: Sequence[Mapping[str, Any]] = (),
) -> None:
    """Amplitude spectra of recorded and simulated signals over the analysis segment, one panel per signal.

    ``simulated``: label -> simulated columns (e.g. {"initial": ..., "calibrated": ...});
    ``matches``: the calibrated run's matches, drawn as markers at f_real.
    """
    from grabtwin.spectra import spectrum
    from grabtwin.spectra.signals import signal_values

    plt = _pyplot()
    t_rec = np.asarray(recorded_columns["time"], dtype=float)
    mask_rec = (t_rec >= segment[0]) & (t_rec <= segment[1])
    present = [s for s in signals if signal_values(recorded_columns, s, mask_rec) is not None]
    f_all = [float(m["f_real_hz"]) for m in matches] or [0.5]
    f_max = min(5.0, max(0.6, 1.3 * max(f_all)))
    fig, axes = plt.subplots(len(present), 1, figsize=(8.0, 2.6 * max(len(present), 1)), squeeze=False)
    styles = {"recorded": {"color": "k", "lw": 1.6}, "initial": {"color": "tab:orange", "lw": 1.0, "ls": "--"},
              "calibrated": {"color": "tab:blue", "lw": 1.2}}
    for ax, sig in zip(axes[:, 0], present):
        unit, scale = _SIGNAL_UNIT.get(sig, ("", 1.0))
        curves = {"recorded": recorded_columns, **simulated}
        for label, cols in curves.items():
            if cols is None:
                continue
            t = np.asarray(cols["time"], dtype=float)
            mask = (t >= segment[0]) & (t <= segment[1])
            values = signal_values(cols, sig, mask)
            if values is None:
                continue
            freq, amp = spectrum(t[mask], values, f_max_hz=f_max, name=sig)
            ax.semilogy(freq, np.maximum(amp * scale, 1e-12), label=label, **styles.get(label, {}))
        for m in matches:
            if m["signal"] == sig:
                ax.axvline(float(m["f_real_hz"]), color="k", lw=0.5, alpha=0.4)
        ax.set_xlim(0.0, f_max)
        ax.set_ylabel(f"{sig} [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("frequency [Hz]")
    fig.suptitle(f"{title}: amplitude spectra over {segment[0]:.1f}-{segment[1]:.1f} s", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_design(path: str | Path, runs: Sequence[RunRecord], factors: Sequence[Factor], best: RunRecord) -> None:
    """FID over the design: by run (initial, DOE, refinement) and against each factor."""
    plt = _pyplot()
    n_panels = 1 + len(factors)
    cols = min(3, n_panels)
    rows_n = math.ceil(n_panels / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 3.2 * rows_n), squeeze=False)
    flat = list(axes.ravel())
    colours = {"initial": "tab:orange", "doe": "tab:gray", "refine": "tab:blue"}
    ok = [r for r in runs if r.status == "ok"]
    failed = [r for r in runs if r.status != "ok"]
    fids = [r.fid for r in ok]
    floor = min(fids) if fids else 0.0

    ax = flat[0]
    for k, r in enumerate(runs):
        if r.status == "ok":
            ax.plot(k, r.fid, "o", ms=3, color=colours[r.phase])
        else:
            ax.plot(k, floor, "x", ms=4, color="tab:red")
    ax.plot(runs.index(best), best.fid, "*", ms=12, color="tab:green")
    ax.set_xlabel("run (initial, design, refinement)")
    ax.set_ylabel("FID")
    ax.set_title(f"{len(ok)} ok, {len(failed)} failed; best {best.fid:.4f}", fontsize=9)
    ax.grid(True, alpha=0.3)

    for ax, f in zip(flat[1:], factors):
        for phase in ("doe", "refine", "initial"):
            pts = [(r.parameters[f.key], r.fid) for r in ok if r.phase == phase and f.key in r.parameters]
            if pts:
                x, y = zip(*pts)
                ax.plot(x, y, "o", ms=3, color=colours[phase], label=phase)
        ax.plot(best.parameters[f.key], best.fid, "*", ms=12, color="tab:green", label="best")
        # A little room past the bounds, so that points on a bound stay visible.
        if f.log_scale:
            ax.set_xscale("log")
            pad = (f.high / f.low) ** 0.03
            ax.set_xlim(f.low / pad, f.high * pad)
        else:
            pad = 0.03 * (f.high - f.low)
            ax.set_xlim(f.low - pad, f.high + pad)
        ax.axvline(f.low, color="k", lw=0.6, alpha=0.5)
        ax.axvline(f.high, color="k", lw=0.6, alpha=0.5)
        ax.set_xlabel(f.key, fontsize=8)
        ax.set_ylabel("FID")
        ax.grid(True, alpha=0.3)
    if factors:
        flat[1].legend(fontsize=7)
    for ax in flat[n_panels:]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --- everything at once -----------------------------------------------------------
def _plot_names(recorded: Sequence[Any]) -> list[str]:
    names, taken = [], set()
    for k, rec in enumerate(recorded):
        stem = Path(rec.path).stem
        name = f"spectra_{stem}.png" if stem not in taken else f"spectra_{stem}_{k + 1}.png"
        taken.add(stem)
        names.append(name)
    return names


def write_outputs(
    *,
    out: Path,
    datasheet: Datasheet,
    objective: Any,  # grabtwin.calibrate.objective.ReplayObjective
    recorded: Sequence[Any],
    factors: Sequence[Factor],
    outcome: Any,  # grabtwin.calibrate.calibration.CalibrationOutcome
    records: Sequence[RunRecord],
    settings: Mapping[str, Any],
    timing: Mapping[str, Any],
) -> dict[str, Any]:
    """calibrated.toml, the plots and result.json in ``out``; returns the result document."""
    out = Path(out)
    calibrated_ds = write_calibrated_datasheet(out / "calibrated.toml", datasheet, outcome.best_parameters)
    best = next(r for r in records if (r.phase, r.run_index) == (outcome.best_phase, outcome.best_run_index))
    initial = next((r for r in records if r.phase == "initial" and r.status == "ok"), None)
    rows = frequency_rows(best.components, None if initial is None else initial.components)
    fid_initial_by_log = {} if initial is None else {d["log"]: d["fid"] for d in initial.components["logs"]}

    plots = []
    at_rest: dict[tuple[str, str], float | None] = {}
    for rec, name, cal_log in zip(recorded, _plot_names(recorded), best.components["logs"]):
        simulated = {
            "initial": None if initial is None else objective.simulate(datasheet, rec).columns,
            "calibrated": objective.simulate(calibrated_ds, rec).columns,
        }
        plot_spectra(out / name, rec.name, rec.segment, objective.signals, rec.log.columns, simulated,
                     cal_log["matches"])
        plots.append(name)
        held = dataclasses.replace(rec, log=hold_at_rest(rec.log, rec.segment))
        _, swing = objective.score(objective.simulate(calibrated_ds, held).columns, held)
        at_rest.update({(cal_log["log"], d): row["zeta_sim"] for d, row in swing.rows().items()})
    plot_design(out / "fid_design.png", list(records), factors, best)
    plots.append("fid_design.png")

    initial_doc = None if initial is None else initial.components
    result_terms = list(best.components.get("terms", ["fid"]))
    matches = [m for d in best.components["logs"] for m in d["matches"]]
    result: dict[str, Any] = {
        # The FID of the chosen run, whatever the objective that chose it.
        "fid": _mean_over_logs(best.components, "fid"),
        "fid_initial": _mean_over_logs(initial_doc, "fid"),
        "gain_fidelity": _mean_over_logs(best.components, "gain_fidelity"),
        "gain_fidelity_initial": _mean_over_logs(initial_doc, "gain_fidelity"),
        "decay_fidelity": _mean_over_logs(best.components, "decay_fidelity"),
        "decay_fidelity_initial": _mean_over_logs(initial_doc, "decay_fidelity"),
        "objective": {"terms": result_terms, "value": outcome.best_fid, "value_initial": outcome.initial_fid,
                      "value_design_best": outcome.doe_best_fid},
        "runs": outcome.runs_done,
        "components": [
            {
                "signal": r.signal,
                "f_real_hz": r.f_real_hz,
                "f_sim_hz": r.f_sim_hz,
                "weight": r.weight,
                "log": r.log,
                "f_sim_initial_hz": r.f_sim_initial_hz,
                "a_real": m.get("a_real"),
                "a_sim": m.get("a_sim"),
                "zeta_real": m.get("zeta_real"),
                "zeta_sim": m.get("zeta_sim"),
            }
            for r, m in zip(rows, matches)
        ],
        "swing": [dataclasses.asdict(r) for r in swing_rows(best.components, initial_doc, at_rest)],
        "parameters": {
            "initial": dict(outcome.initial_parameters),
            "calibrated": dict(outcome.best_parameters),
        },
        "fid_per_log": [
            {"log": d["log"], "fid_initial": fid_initial_by_log.get(d["log"]), "fid": d["fid"],
             "gain_fidelity": d.get("gain_fidelity"), "decay_fidelity": d.get("decay_fidelity"),
             "segment_s": d["segment_s"]}
            for d in best.components["logs"]
        ],
        "best_run": {"phase": outcome.best_phase, "run_index": outcome.best_run_index},
        # The design's best value of the objective: its FID when the objective is FID alone.
        "fid_design_best": outcome.doe_best_fid if result_terms == ["fid"] else None,
        "runs_failed": outcome.runs_failed,
        "runs_by_phase": {"initial": sum(r.phase == "initial" for r in records), "doe": outcome.doe_runs,
                          "refine": outcome.refine_runs},
        "refine_starts": [
            {"cost0": s.cost0, "best_cost": s.best_cost, "evaluations": s.evaluations, "stop_reason": s.stop_reason}
            for s in outcome.refine_starts
        ],
        "factors": [
            {"key": f.key, "low": f.low, "high": f.high, "log_scale": f.log_scale, "levels": f.levels,
             **({} if f.start is None else {"start": f.start})}
            for f in factors
        ],
        "at_bounds": [{"key": f.key, "side": side} for f, side in at_bounds(factors, outcome.best_parameters)],
        "settings": dict(settings),
        "timing": dict(timing),
        "outputs": {"datasheet": "calibrated.toml", "store": "runs.sqlite", "plots": plots},
    }
    write_result(out / "result.json", result)
    return result


def summary_text(result: Mapping[str, Any], factors: Sequence[Factor]) -> str:
    """What the command prints: FIDs, the frequency table, the parameters, notes, files."""
    rows = [
        FrequencyRow(c["log"], c["signal"], c["f_real_hz"], c["f_sim_initial_hz"], c["f_sim_hz"], c["weight"])
        for c in result["components"]
    ]
    fid0 = result["fid_initial"]
    best = result["best_run"]
    timing = result["timing"]
    objective = result["objective"]
    lines = [
        f"initial FID    {'failed' if fid0 is None else f'{fid0:.4f}'}  (datasheet ballpark)",
        (f"calibrated FID {result['fid']:.4f}  ({best['phase']} run {best['run_index']}; {result['runs']} runs, "
         f"{result['runs_failed']} failed; {timing['wall_s']:.1f} s)"),
    ]
    for name in ("gain", "decay"):
        v, v0 = result[f"{name}_fidelity"], result[f"{name}_fidelity_initial"]
        if v is not None:
            lines.append(f"{name} fidelity {'-' if v0 is None else f'{v0:.4f}'} -> {v:.4f}")
    if objective["terms"] != ["fid"]:
        lines.append(f"objective {'+'.join(objective['terms'])}: {objective['value']:.4f} (the mean of its terms)")
    if len(result["fid_per_log"]) > 1:
        for d in result["fid_per_log"]:
            f0 = d["fid_initial"]
            lines.append(f"  {d['log']}: {'-' if f0 is None else f'{f0:.4f}'} -> {d['fid']:.4f}")
    swing = [SwingRow(**r) for r in result.get("swing", [])]
    lines += ["", format_table(rows), *(["", format_swing_table(swing)] if swing else []), "",
              format_parameters(factors, result["parameters"]["initial"], result["parameters"]["calibrated"])]
    for b in result["at_bounds"]:
        lines.append(f"note: {b['key']} is at the {b['side']} end of its range: the best value may lie outside; "
                     "widen the range with --factors")
    thr = timing.get("design_throughput_sim_s_per_wall_s")
    if thr:
        lines.append(f"design throughput {thr:.0f} simulated s per wall s "
                     f"({timing['design_runs_executed_now']} runs in {timing['design_wall_s']:.1f} s)")
    out = result["outputs"]
    lines.append(f"wrote {out['datasheet']}, result.json, {', '.join(out['plots'])} (store {out['store']})")
    return "\n".join(lines)
