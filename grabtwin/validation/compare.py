"""Backend cross-check: one log replayed on PyBullet and on MuJoCo from the
same URDF, compared by the oscillation components of what each produced.

What is compared. Both replays are analysed over the recorded log's
longest free-oscillation segment (grabtwin.spectra.longest_free_segment on
the recording, so both engines are measured over the same window) with
grabtwin.spectra.signal_components: the pressure signals (slew_dp,
luff_piston) and the grab's motion (grab_tangential, grab_radial).

Matching. Per signal, the components of the two engines are paired one to
one by frequency: the assignment (Hungarian algorithm) that minimises the
sum of relative frequency distances |f_a - f_b| / mean(f_a, f_b), a pair
further apart than MATCH_GATE (25 %) being no pair. The gate is wider than
any tolerance one would set, so a mode one engine moved by a few percent is
still reported as a large deviation of a pair rather than as two strays;
components of one signal are at least one Rayleigh bin (1/T, 10 % of the
swing frequency on a 65 s segment) apart, so the assignment is unambiguous
for the modes that matter.

Which deviations count (exit 1 when one exceeds the tolerance):

* the relative frequency deviation (f_mujoco - f_pybullet) / f_pybullet of
  every matched pair, against the tolerance (default 1 %). Frequencies are
  what the twin is calibrated and validated on (grabtwin.calibrate's FID
  uses nothing else); they belong to the machine.
* a component without a partner whose amplitude is at least
  SIGNIFICANT_AMPLITUDE (10 %) of the strongest component of its signal in
  the same engine: a mode that one engine shows and the other does not.
  Weaker strays are reported only: the estimator keeps the four strongest
  components, and which of two weak ones makes the cut is not a property
  of the engine.

Reported, not counted: the relative amplitude deviation and both damping
ratios of each pair. Amplitudes at the start of the segment depend on how
the replay arrived there (the tracking controller's transient at the stop)
as much as on the engine; an engine that adds damping is caught by
``grabtwin validate``'s damping checks, whose reference is exactly zero.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from grabtwin.io.datasheet import Datasheet
from grabtwin.io.machine_log import MachineLog
from grabtwin.model.parameters import mechanical_model
from grabtwin.spectra import (
    DEFAULT_SIGNALS,
    Component,
    longest_free_segment,
    signal_components,
    spectrum,
)
from grabtwin.spectra.signals import signal_values
from grabtwin.twin.machine import BACKENDS
from grabtwin.twin.replay import ReplayOptions, ReplayResult, replay
from grabtwin.validation.free_swing import hanging_grab
from grabtwin.validation.pendulum import swing_frequencies_hz

DEFAULT_TOLERANCE = 0.01
MATCH_GATE = 0.25
SIGNIFICANT_AMPLITUDE = 0.1
# Labels for the table: a component within 5 % of a closed-form swing mode
# (or of a harmonic of the fundamental) is named after it. The closed form
# holds the boom rigid, the replay does not; they differ by < 0.5 % on the
# samples.
LABEL_GATE = 0.05
# Plane of swing each signal follows (grabtwin.spectra.signals).
SIGNAL_PLANE = {"slew_dp": "tangential", "grab_tangential": "tangential",
                "luff_piston": "radial", "luff_rod": "radial", "grab_radial": "radial"}
SIGNAL_UNIT = {"slew_dp": ("bar", 1e-5), "luff_piston": ("bar", 1e-5), "luff_rod": ("bar", 1e-5),
               "grab_tangential": ("m", 1.0), "grab_radial": ("m", 1.0)}
BACKEND_LABEL = {"pybullet": "PyBullet", "mujoco": "MuJoCo"}


@dataclass(frozen=True)
class ComponentPair:
    label: str  # "swing mode 1", "2 x swing", ... or ""
    components: Mapping[str, Component]  # by backend
    frequency_deviation: float  # (f_second - f_first) / f_first, counted
    amplitude_deviation: float  # (A_second - A_first) / A_first, reported

    def passed(self, tolerance: float) -> bool:
        return math.isfinite(self.frequency_deviation) and abs(self.frequency_deviation) <= tolerance


@dataclass(frozen=True)
class Stray:
    """A component with no partner in the other engine."""

    backend: str
    component: Component
    relative_amplitude: float  # to the strongest component of the signal in that engine

    @property
    def significant(self) -> bool:
        return self.relative_amplitude >= SIGNIFICANT_AMPLITUDE


@dataclass(frozen=True)
class SignalComparison:
    signal: str
    components: Mapping[str, tuple[Component, ...]]  # by backend, strongest first
    pairs: tuple[ComponentPair, ...]  # by frequency
    strays: tuple[Stray, ...]


@dataclass(frozen=True)
class Comparison:
    backends: tuple[str, str]
    hydraulics: str
    tolerance: float
    segment_s: tuple[float, float]
    swing_modes_hz: Mapping[str, tuple[float, ...]]  # closed form by plane, for the labels
    signals: tuple[SignalComparison, ...]
    wall_time_s: Mapping[str, float]

    @property
    def max_frequency_deviation(self) -> float:
        devs = [abs(p.frequency_deviation) for s in self.signals for p in s.pairs]
        return max(devs) if devs else 0.0

    @property
    def failures(self) -> list[str]:
        out = []
        a, b = self.backends
        for s in self.signals:
            for p in s.pairs:
                if not p.passed(self.tolerance):
                    fa, fb = (p.components[k].frequency_hz for k in self.backends)
                    out.append(f"{s.signal}: {p.label or 'component'} at {fa:.5g} Hz ({a}) vs {fb:.5g} Hz ({b}): "
                               f"deviation {p.frequency_deviation:+.3%} exceeds {self.tolerance:.3%}")
            for st in s.strays:
                if st.significant:
                    other = b if st.backend == a else a
                    out.append(f"{s.signal}: {st.backend} has a component at {st.component.frequency_hz:.5g} Hz "
                               f"({st.relative_amplitude:.0%} of the strongest) that {other} does not")
        return out

    @property
    def passed(self) -> bool:
        return not self.failures


@dataclass(frozen=True)
class CompareRun:
    comparison: Comparison
    replays: Mapping[str, ReplayResult]


# --- matching --------------------------------------------------------------------


def match_components(first: Sequence[Component], second: Sequence[Component],
                     gate: float = MATCH_GATE) -> tuple[list[tuple[int, int]], list[int], list[int]]:
    """One-to-one pairing by frequency (indices into ``first`` and
    ``second``): the assignment minimising the summed relative distances,
    pairs further apart than ``gate`` dropped. Returns (pairs, unmatched
    first, unmatched second)."""
    if not first or not second:
        return [], list(range(len(first))), list(range(len(second)))
    fa = np.array([c.frequency_hz for c in first])
    fb = np.array([c.frequency_hz for c in second])
    cost = np.abs(fa[:, None] - fb[None, :]) / (0.5 * (fa[:, None] + fb[None, :]))
    # Pairs beyond the gate must not be chosen just to cover more components.
    big = 1.0 + cost.size * gate
    rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
    pairs = [(int(i), int(j)) for i, j in zip(rows, cols) if cost[i, j] <= gate]
    left_a = sorted(set(range(len(first))) - {i for i, _ in pairs})
    left_b = sorted(set(range(len(second))) - {j for _, j in pairs})
    return sorted(pairs, key=lambda p: fa[p[0]]), left_a, left_b


def _label(frequency_hz: float, modes: Sequence[float]) -> str:
    candidates = [(f"swing mode {k + 1}", f) for k, f in enumerate(modes)]
    if modes:
        candidates += [("2 x swing", 2.0 * modes[0]), ("3 x swing", 3.0 * modes[0])]
    name, f = min(candidates, key=lambda c: abs(frequency_hz / c[1] - 1.0))
    return name if abs(frequency_hz / f - 1.0) <= LABEL_GATE else ""


def _unique_labels(pairs: list[ComponentPair], first: str, modes: Sequence[float]) -> list[ComponentPair]:
    """A label names at most one pair of a signal: the nearest to it."""
    targets = dict(zip([f"swing mode {k + 1}" for k in range(len(modes))], modes))
    if modes:
        targets.update({"2 x swing": 2.0 * modes[0], "3 x swing": 3.0 * modes[0]})
    best: dict[str, int] = {}
    for i, p in enumerate(pairs):
        if p.label:
            d = abs(p.components[first].frequency_hz / targets[p.label] - 1.0)
            j = best.get(p.label)
            if j is None or d < abs(pairs[j].components[first].frequency_hz / targets[p.label] - 1.0):
                best[p.label] = i
    keep = set(best.values())
    return [p if i in keep or not p.label else dataclasses.replace(p, label="") for i, p in enumerate(pairs)]


def compare_signals(components: Mapping[str, Mapping[str, Sequence[Component]]], backends: tuple[str, str],
                    swing_modes_hz: Mapping[str, Sequence[float]]) -> list[SignalComparison]:
    """Pair the components of each signal between the two backends."""
    a, b = backends
    out = []
    for signal in components[a]:
        ca, cb = list(components[a][signal]), list(components[b].get(signal, ()))
        pairs, left_a, left_b = match_components(ca, cb)
        modes = swing_modes_hz.get(SIGNAL_PLANE.get(signal, ""), ())
        plist = []
        for i, j in pairs:
            x, y = ca[i], cb[j]
            plist.append(ComponentPair(
                label=_label(x.frequency_hz, modes), components={a: x, b: y},
                frequency_deviation=y.frequency_hz / x.frequency_hz - 1.0,
                amplitude_deviation=y.amplitude / x.amplitude - 1.0 if x.amplitude > 0 else math.nan,
            ))
        plist = _unique_labels(plist, a, modes)
        strays = []
        for backend, comps, left in ((a, ca, left_a), (b, cb, left_b)):
            top = max((c.amplitude for c in comps), default=0.0)
            strays += [Stray(backend, comps[k], comps[k].amplitude / top if top > 0 else 1.0) for k in left]
        out.append(SignalComparison(signal, {a: tuple(ca), b: tuple(cb)}, tuple(plist), tuple(strays)))
    return out


# --- running ---------------------------------------------------------------------


def closed_form_swing_modes(ds: Datasheet, cable_length_m: float) -> dict[str, tuple[float, ...]]:
    model = mechanical_model(ds, cable_length_m)
    return {plane: tuple(swing_frequencies_hz(hanging_grab(model, plane), 2)) for plane in ("tangential", "radial")}


def run_compare(ds: Datasheet, log: MachineLog, options: ReplayOptions | None = None, *,
                tolerance: float = DEFAULT_TOLERANCE, signals: Sequence[str] = DEFAULT_SIGNALS) -> CompareRun:
    """Replay ``log`` on both backends (``options.backend`` is ignored;
    default options: the replay's) and compare their components over the
    recording's free segment."""
    options = ReplayOptions() if options is None else options
    if not (math.isfinite(tolerance) and tolerance > 0.0):
        raise ValueError(f"tolerance must be a positive number (got {tolerance!r})")
    segment = longest_free_segment(log.columns)
    backends = (BACKENDS[0], BACKENDS[1])
    replays = {b: replay(ds, log, dataclasses.replace(options, backend=b)) for b in backends}
    components = {b: signal_components(replays[b].columns, signals, segment=segment) for b in backends}
    t = log.time
    in_segment = (t >= segment[0]) & (t <= segment[1])
    cable = float(np.median(log["cable_length"][in_segment]))
    modes = closed_form_swing_modes(ds, cable)
    comparison = Comparison(
        backends=backends, hydraulics=options.hydraulics, tolerance=tolerance,
        segment_s=(float(segment[0]), float(segment[1])), swing_modes_hz=modes,
        signals=tuple(compare_signals(components, backends, modes)),
        wall_time_s={b: replays[b].wall_time_s for b in backends},
    )
    return CompareRun(comparison, replays)


# --- output ----------------------------------------------------------------------


def _component_json(c: Component) -> dict:
    return {"frequency_hz": c.frequency_hz, "amplitude": c.amplitude, "damping_ratio": c.damping_ratio,
            "snr_db": c.snr_db}


def to_json(cmp: Comparison, *, datasheet: str = "", log: str = "") -> dict:
    from grabtwin.validation.suite import finite_or_none

    a, b = cmp.backends
    signals = {}
    for s in cmp.signals:
        signals[s.signal] = {
            "pairs": [
                {"label": p.label,
                 "frequency_hz": {k: p.components[k].frequency_hz for k in cmp.backends},
                 "amplitude": {k: p.components[k].amplitude for k in cmp.backends},
                 "damping_ratio": {k: p.components[k].damping_ratio for k in cmp.backends},
                 "frequency_deviation": p.frequency_deviation,
                 "amplitude_deviation": p.amplitude_deviation,
                 "counted": True, "passed": p.passed(cmp.tolerance)}
                for p in s.pairs
            ],
            "unmatched": [
                {"backend": st.backend, **_component_json(st.component),
                 "relative_amplitude": st.relative_amplitude, "counted": st.significant}
                for st in s.strays
            ],
        }
    data = {
        "datasheet": datasheet, "log": log, "hydraulics": cmp.hydraulics,
        "backends": list(cmp.backends), "tolerance": cmp.tolerance,
        "deviation": f"(f_{b} - f_{a}) / f_{a} of each matched component; amplitude deviation reported",
        "segment_s": list(cmp.segment_s),
        "swing_modes_closed_form_hz": {k: list(v) for k, v in cmp.swing_modes_hz.items()},
        "components": {k: {s.signal: [_component_json(c) for c in s.components[k]] for s in cmp.signals}
                       for k in cmp.backends},
        "comparison": signals,
        "max_frequency_deviation": cmp.max_frequency_deviation,
        "replay_wall_time_s": dict(cmp.wall_time_s),
        "passed": cmp.passed,
        "failures": cmp.failures,
    }
    return finite_or_none(data)


def format_table(cmp: Comparison) -> str:
    a, b = cmp.backends
    la, lb = BACKEND_LABEL.get(a, a), BACKEND_LABEL.get(b, b)
    head = ["signal", "component", f"f {la} [Hz]", f"f {lb} [Hz]", "df", f"A {la}", f"A {lb}", "dA", "ok"]
    body = []
    for s in cmp.signals:
        unit, scale = SIGNAL_UNIT.get(s.signal, ("", 1.0))
        for p in s.pairs:
            x, y = p.components[a], p.components[b]
            body.append([s.signal, p.label or "-", f"{x.frequency_hz:.5f}", f"{y.frequency_hz:.5f}",
                         f"{p.frequency_deviation:+.2e}", f"{x.amplitude * scale:.4g} {unit}",
                         f"{y.amplitude * scale:.4g} {unit}", f"{p.amplitude_deviation:+.1e}",
                         "yes" if p.passed(cmp.tolerance) else "NO"])
        for st in s.strays:
            fa = f"{st.component.frequency_hz:.5f}" if st.backend == a else "-"
            fb = f"{st.component.frequency_hz:.5f}" if st.backend == b else "-"
            amp = f"{st.component.amplitude * scale:.4g} {unit}"
            body.append([s.signal, "unmatched", fa, fb, "-", amp if st.backend == a else "-",
                         amp if st.backend == b else "-", "-", "NO" if st.significant else "(weak)"])
        if not s.pairs and not s.strays:
            body.append([s.signal, "no components", "-", "-", "-", "-", "-", "-", "yes"])
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(x.ljust(w) for x, w in zip(row, widths)) for row in body]
    return "\n".join(lines)


def plot_spectra(run: CompareRun, path: Path, *, f_max_hz: float | None = None) -> Path:
    """One panel per signal: both engines' spectra over the segment, their
    components marked on the curves."""
    import matplotlib

    matplotlib.use("Agg")  # files only; never needs a display
    import matplotlib.pyplot as plt

    cmp = run.comparison
    t0, t1 = cmp.segment_s
    top = max((c.frequency_hz for s in cmp.signals for cs in s.components.values() for c in cs), default=1.0)
    f_max = f_max_hz or min(5.0, max(1.0, 1.5 * top))
    n = len(cmp.signals)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n + 0.6), squeeze=False)
    styles = {cmp.backends[0]: ("tab:blue", "-", "o"), cmp.backends[1]: ("tab:orange", "--", "x")}
    for ax, s in zip(axes[:, 0], cmp.signals):
        unit, scale = SIGNAL_UNIT.get(s.signal, ("", 1.0))
        for backend in cmp.backends:
            cols = run.replays[backend].columns
            t = cols["time"]
            mask = (t >= t0) & (t <= t1)
            values = signal_values(cols, s.signal, mask)
            if values is None:
                continue
            freq, amp = spectrum(t[mask], values, f_max_hz=f_max, name=s.signal)
            color, line, marker = styles[backend]
            ax.semilogy(freq, amp * scale, line, color=color, lw=1.0, label=BACKEND_LABEL.get(backend, backend))
            fc = [c.frequency_hz for c in s.components[backend]]
            if fc:
                ax.semilogy(fc, np.interp(fc, freq, amp) * scale, marker, color=color, ms=7, mew=1.5,
                            fillstyle="none", linestyle="none")
        for p in s.pairs:
            if p.label:
                f = p.components[cmp.backends[0]].frequency_hz
                ax.annotate(p.label, (f, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                            textcoords="offset points", fontsize=7, color="0.3")
                ax.axvline(f, color="0.8", lw=0.6, zorder=0)
        ax.set_xlim(0.0, f_max)
        ax.set_ylabel(f"{s.signal} [{unit}]")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("frequency [Hz]")
    fig.suptitle(f"spectra over the free segment {t0:.1f}-{t1:.1f} s (hydraulics {cmp.hydraulics}); "
                 f"markers: components", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(run: CompareRun, out_dir: Path, *, datasheet: str = "", log: str = "") -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "compare.json"
    data = to_json(run.comparison, datasheet=datasheet, log=log)
    json_path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    png_path = plot_spectra(run, out_dir / "spectra.png")
    return json_path, png_path
