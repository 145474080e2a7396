"""The calibration objective: candidate datasheet values -> FID of the twin against the recordings.

For each recorded log the objective replays the log on the twin built from
the candidate datasheet (``with_values``), takes the oscillation components
of the simulated log over the *recorded* log's longest free segment (both are
analysed over the same window, so a frequency difference is the model's, not
the window's), and scores them against the recorded components with
:func:`grabtwin.calibrate.fidelity.fidelity`.

Several logs (one machine at several cable lengths or motions) are combined
by the mean of their FIDs. Each log's FID is already normalised to 1 and each
log is one experiment of equal standing, the way the FID itself gives every
signal an equal share; the mean keeps that, stays a smooth function of the
simulated frequencies (a min would hand the optimiser the kinks of whichever
log is worst), and is the FID of the pooled component set with every log's
weights scaled by 1/n. A product or a power-weighted pool would let one long,
strong log drown a short one at another cable length, which is the log that
pins the pendulum length down.

Beside the FID each log gets its swing figures, recorded against simulated
(grabtwin.calibrate.swing_fidelity: per direction the pressure per metre of
grab swing and the damping ratio, with a gain and a decay fidelity). The
value the calibration maximises is the mean over logs of the mean of the
chosen ``terms``: ``("fid",)`` by default, the source design's objective;
``"gain"`` and ``"decay"`` add those fidelities, for a twin that is to be
right in amplitude and decay as well. The document always carries all three.

The objective is a frozen dataclass of paths and settings, so it pickles to
worker processes cheaply. Each worker loads the logs and computes the
recorded components once (they do not depend on the candidate) and keeps
them in a per-instance cache that is never pickled.

A candidate the datasheet rejects (``DatasheetError``), a replay that
diverges or a simulated log without components raises: the calibration
machinery records the run as failed with that error and goes on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grabtwin.calibrate.factors import Factor
from grabtwin.calibrate.fidelity import FidelityResult, fidelity
from grabtwin.calibrate.swing_fidelity import SwingComparison, compare_swing, swing_figures
from grabtwin.io.datasheet import Datasheet, with_values
from grabtwin.spectra import DEFAULT_SIGNALS, Component

__all__ = [
    "OBJECTIVE_TERMS",
    "ObjectiveError",
    "RecordedLog",
    "ReplayObjective",
    "TermUnavailable",
    "factors_unused_by",
    "fmu_datasheet_keys",
    "keys_unused_by",
]


class ObjectiveError(RuntimeError):
    """One evaluation of the objective failed (message names the log and the cause)."""


class TermUnavailable(ValueError):
    """A recorded log lacks what a chosen objective term needs (the message names the log and the term)."""


# What each term needs of a recorded log, said when a log lacks it.
OBJECTIVE_TERMS: dict[str, str] = {
    "fid": "oscillation components",
    "gain": "grab_x and grab_y (the commissioning sensors), for the pressure per metre of grab swing",
    "decay": "a swing component with a damping estimate",
}


# Which datasheet keys each FMU reads is its mapping file's business (the
# [parameters] `key` entries: grabtwin/fmus/*/mapping.toml for ours, the
# supplier's file for theirs); this module reads them from there. What the
# twin itself reads of the drive sections, beside any FMU, is stated here:
#
# * an ideal drive reports the pressure equivalents of its effort
#   (grabtwin.twin.pressures: displacement, gear, efficiency, areas, the
#   supply/tank level; the luff lever arm from the pin geometry);
# * around an FMU drive, the cascade's effort loop and tracking PID
#   (grabtwin.twin.drives, grabtwin.twin.replay) read the oil column, the
#   valve and the spool's time constant for their gains: everything of ours
#   but the leakage and the relief setting, which only the FMU sees.
_IDEAL_DRIVE_READS: Mapping[str, frozenset[str]] = {
    "slew": frozenset({"motors", "motor_displacement_m3", "gear_ratio", "mech_efficiency",
                       "supply_pressure_pa", "tank_pressure_pa"}),
    "luff": frozenset({"cylinders", "piston_diameter_m", "rod_diameter_m", "tank_pressure_pa",
                       "base_x_m", "base_z_m", "boom_attach_m"}),
}
_CONTROLLER_READS: Mapping[str, frozenset[str]] = {
    "slew": _IDEAL_DRIVE_READS["slew"] | {"line_volume_m3", "bulk_modulus_pa", "valve_rated_flow_m3_s",
                                          "valve_rated_dp_pa", "valve_time_constant_s"},
    "luff": _IDEAL_DRIVE_READS["luff"] | {"line_volume_m3", "bulk_modulus_pa", "supply_pressure_pa",
                                          "valve_rated_flow_m3_s", "valve_rated_dp_pa", "valve_time_constant_s"},
}
_FMU_DRIVES: Mapping[str, tuple[str, ...]] = {"none": (), "slew": ("slew",), "full": ("slew", "luff")}


# With an ideal slew drive the tracking loop makes the carriage follow the
# log kinematically: its inertia, friction and damping change the drive
# torque's level and transients, not the oscillation frequencies the FID
# scores (measured: <= 0.06 % on the swing over their whole default bands).
# The level is what the pressure gain scores (1.5 times the friction moves
# the sample's gain by 0.64 %, tests/test_calibrate_objective.py), and a ring
# that sticks carries most of the pressure while the carriage stands
# (benchmarks/slew_stiction.py), which moves the FID too (-3.6e-3 there):
# the keys count for an objective with more than the FID, or with a sticking
# ring.
_CARRIAGE_KEYS = (
    "upper_carriage.slew_inertia_kg_m2", "upper_carriage.slew_friction_nm", "upper_carriage.slew_damping_nm_s",
)
# Given (or calibrated), the slew ring sticks (grabtwin.twin.forces.dahl_friction_nm).
RING_STIFFNESS_KEY = "upper_carriage.slew_friction_stiffness_nm_rad"


def fmu_datasheet_keys(drive: str, fmus: Any = None) -> frozenset[str]:
    """Datasheet keys ("section.key") the FMU of ``drive`` ('slew' or 'luff')
    reads: its mapping's ``key`` parameters. ``fmus`` is the replay's
    grabtwin.twin.drives.FmuMappings (None: ours)."""
    from grabtwin.twin.drives import FmuMappings

    fmus = FmuMappings() if fmus is None else fmus
    mapping = fmus.slew_mapping() if drive == "slew" else fmus.luff_mapping()
    return frozenset(mapping.datasheet_keys)


def keys_unused_by(hydraulics: str, fmus: Any = None, terms: Sequence[str] = ("fid",),
                   sticking_ring: bool = False) -> frozenset[str]:
    """Datasheet keys ("section.key") that cannot change the objective
    ``terms`` of a replay with this hydraulics mode and these FMUs
    (``fmus``: the replay's FmuMappings, None for ours): keys an FMU would
    read (ours, or the mapped supplier's) that nothing reads in this mode,
    and (with an ideal slew drive, the FID alone scored and the slew ring
    sliding, ``sticking_ring`` False) the carriage's, read without effect on
    the frequencies."""
    if hydraulics not in _FMU_DRIVES:
        raise ValueError(f"hydraulics: {hydraulics!r} is not one of none, slew, full")
    from grabtwin.twin.drives import FmuMappings

    fmus = FmuMappings() if fmus is None else fmus
    unused: set[str] = set()
    for drive in ("slew", "luff"):
        section = f"{drive}_drive."
        fmu_read = fmu_datasheet_keys(drive, fmus)
        candidates = fmu_datasheet_keys(drive, FmuMappings()) | fmu_read
        if drive in _FMU_DRIVES[hydraulics]:
            read = {section + k for k in _CONTROLLER_READS[drive]} | fmu_read
        else:
            read = {section + k for k in _IDEAL_DRIVE_READS[drive]}
        unused |= candidates - read
    if "slew" not in _FMU_DRIVES[hydraulics] and tuple(terms) == ("fid",) and not sticking_ring:
        unused |= set(_CARRIAGE_KEYS)
    return frozenset(unused)


def factors_unused_by(factors: Sequence[Factor], hydraulics: str, fmus: Any = None,
                      terms: Sequence[str] = ("fid",), sticking_ring: bool = False) -> tuple[Factor, ...]:
    """The factors a replay with this hydraulics mode (and these FMUs) cannot
    see in the objective ``terms`` (calibrating them is noise). A factor on
    the ring's pre-sliding stiffness makes the ring a sticking one."""
    sticking = sticking_ring or any(f.key == RING_STIFFNESS_KEY for f in factors)
    unused = keys_unused_by(hydraulics, fmus, terms, sticking)
    return tuple(f for f in factors if f.key in unused)


@dataclass(frozen=True, eq=False)
class RecordedLog:
    """A recorded log prepared for scoring: the log, its analysis window and its components."""

    path: str
    log: Any  # grabtwin.io.machine_log.MachineLog
    segment: tuple[float, float]
    components: dict[str, list[Component]]

    @property
    def name(self) -> str:
        return Path(self.path).name


def _components_json(result: FidelityResult) -> list[dict[str, Any]]:
    return [
        {
            "signal": m.signal,
            "f_real_hz": m.f_real_hz,
            "f_sim_hz": m.f_sim_hz,
            "weight": m.weight,
            "df": m.df,
            "a_real": m.a_real,
            "a_sim": m.a_sim,
            "zeta_real": m.zeta_real,
            "zeta_sim": m.zeta_sim,
        }
        for m in result.matches
    ]


def _has_term(recorded_components: Mapping[str, Sequence[Component]], term: str) -> bool:
    figures = swing_figures(recorded_components).values()
    if term == "gain":
        return any(f.pressure_per_m is not None for f in figures)
    if term == "decay":
        return any(f.zeta is not None for f in figures)
    return True


@dataclass(frozen=True)
class ReplayObjective:
    """``objective(params) -> (fid, components)`` for :func:`run_calibration`.

    ``datasheet``: the ballpark machine; a candidate is ``with_values(datasheet, params)``.
    ``log_paths``: the recorded logs (CSV/Parquet), all of this machine.
    ``options``: the replay options (backend, hydraulics, step, rope segments ...).
    ``signals``: the signals whose components are compared.
    ``swing_band_hz``: shapes the FID's default weights (see fidelity); None: power weights.

    ``terms``: what the returned value averages (module docstring).

    Returns the mean over the logs of the chosen terms' mean (the mean FID
    with the default terms) and, as components, a JSON-able
    ``{"terms": [...], "logs": [{"log", "fid", "gain_fidelity",
    "decay_fidelity", "score", "segment_s", "matches": [{signal, f_real_hz,
    f_sim_hz, weight, df, a_real, a_sim, zeta_real, zeta_sim}, ...],
    "swing": {direction: {...}}}, ...]}``; each log's weights sum to 1.
    """

    datasheet: Datasheet
    log_paths: tuple[str, ...]
    options: Any  # grabtwin.twin.replay.ReplayOptions
    signals: tuple[str, ...] = DEFAULT_SIGNALS
    swing_band_hz: tuple[float, float] | None = None
    terms: tuple[str, ...] = ("fid",)
    # Worker-local cache of the recorded logs and their components; not part
    # of the objective's identity and never pickled (each worker builds its own).
    _recorded: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.log_paths:
            raise ValueError("ReplayObjective needs at least one recorded log")
        if isinstance(self.log_paths, (str, Path)):
            raise TypeError(f"log_paths must be a sequence of paths, got the single path {self.log_paths!r}")
        object.__setattr__(self, "log_paths", tuple(str(p) for p in self.log_paths))
        object.__setattr__(self, "signals", tuple(self.signals))
        terms = tuple(self.terms)
        unknown = [t for t in terms if t not in OBJECTIVE_TERMS]
        if not terms or unknown or len(set(terms)) != len(terms):
            raise ValueError(f"terms must be distinct names among {', '.join(OBJECTIVE_TERMS)}, got {self.terms!r}")
        object.__setattr__(self, "terms", terms)

    def __getstate__(self) -> dict[str, Any]:
        state = {k: v for k, v in self.__dict__.items() if k != "_recorded"}
        return state

    def __setstate__(self, state: Mapping[str, Any]) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_recorded", {})

    # -- recorded side (once per worker) ------------------------------------
    def recorded(self) -> list[RecordedLog]:
        """The recorded logs with their free segment and components (cached)."""
        from grabtwin.io.machine_log import read_log
        from grabtwin.spectra import longest_free_segment, signal_components

        out = []
        for path in self.log_paths:
            rec = self._recorded.get(path)
            if rec is None:
                log = read_log(path)
                columns = dict(log.columns)
                try:
                    segment = longest_free_segment(columns)
                    comps = signal_components(columns, self.signals, segment=segment)
                except ValueError as exc:
                    raise ValueError(f"{path}: cannot analyse the recorded log: {exc}") from None
                if not any(comps.values()):
                    raise ValueError(
                        f"{path}: the recorded log has no oscillation components in its free segment "
                        f"{segment[0]:.1f}-{segment[1]:.1f} s; there is nothing to calibrate against"
                    )
                for term in self.terms:
                    if not _has_term(comps, term):
                        raise TermUnavailable(f"{path}: the objective term {term!r} needs {OBJECTIVE_TERMS[term]}, "
                                         "which this log's free segment does not give")
                rec = RecordedLog(path=path, log=log, segment=segment, components=comps)
                self._recorded[path] = rec
            out.append(rec)
        return out

    # -- one log -------------------------------------------------------------
    def simulate(self, datasheet: Datasheet, recorded: RecordedLog):
        """Replay one recorded log on ``datasheet``; returns the ReplayResult."""
        from grabtwin.twin.replay import replay

        try:
            return replay(datasheet, recorded.log, self.options)
        except Exception as exc:
            first = (str(exc).splitlines() or [""])[0]
            raise ObjectiveError(f"{recorded.name}: replay failed: {type(exc).__name__}: {first}") from exc

    def score(self, sim_columns: Mapping[str, Any], recorded: RecordedLog) -> tuple[FidelityResult, SwingComparison]:
        """FID and swing figures of a simulated log of ``recorded`` over the recorded log's segment."""
        from grabtwin.spectra import signal_components

        try:
            sim = signal_components(sim_columns, self.signals, segment=recorded.segment)
        except ValueError as exc:
            raise ObjectiveError(f"{recorded.name}: simulated log cannot be analysed: {exc}") from exc
        return (fidelity(recorded.components, sim, swing_band_hz=self.swing_band_hz),
                compare_swing(recorded.components, sim))

    def evaluate_log(self, datasheet: Datasheet, recorded: RecordedLog) -> tuple[FidelityResult, SwingComparison]:
        return self.score(self.simulate(datasheet, recorded).columns, recorded)

    def candidate(self, params: Mapping[str, float]) -> Datasheet:
        """The candidate datasheet; raises DatasheetError for invalid values."""
        return with_values(self.datasheet, {k: float(v) for k, v in params.items()})

    # -- the objective -------------------------------------------------------
    def __call__(self, params: Mapping[str, float]) -> tuple[float, dict[str, Any]]:
        datasheet = self.candidate(params)
        per_log = []
        for rec in self.recorded():
            result, swing = self.evaluate_log(datasheet, rec)
            terms = {"fid": result.fid, "gain": swing.gain_fidelity, "decay": swing.decay_fidelity}
            # A simulated swing without the figure the recording has scores 0 in
            # compare_swing; a term is None only where the recording lacks it,
            # which recorded() has refused for the chosen terms.
            per_log.append(
                {
                    "log": rec.name,
                    "fid": result.fid,
                    "gain_fidelity": swing.gain_fidelity,
                    "decay_fidelity": swing.decay_fidelity,
                    "score": math.fsum(terms[t] for t in self.terms) / len(self.terms),
                    "segment_s": [float(rec.segment[0]), float(rec.segment[1])],
                    "matches": _components_json(result),
                    "swing": swing.rows(),
                }
            )
        score = math.fsum(p["score"] for p in per_log) / len(per_log)
        return score, {"logs": per_log, "terms": list(self.terms)}
