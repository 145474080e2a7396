"""The replay objective: datasheet values -> FID of the replayed sample logs.

Each replay of an 80-90 s sample log costs ~0.5 s (MuJoCo); the objectives
below share one cached instance per log set so that every test replays only
what it checks.
"""

from __future__ import annotations

import functools
import math
import pickle
from pathlib import Path

import pytest
from conftest import SAMPLE_DIR

from grabtwin.calibrate.calibration import _Evaluate, _Task
from grabtwin.calibrate.factors import default_factors
from grabtwin.calibrate.objective import (
    ObjectiveError,
    ReplayObjective,
    factors_unused_by,
    keys_unused_by,
)
from grabtwin.io.datasheet import DatasheetError, flat_values, load_datasheet
from grabtwin.twin.replay import ReplayOptions
from grabtwin.validation.pendulum import HangingGrab, swing_frequencies_hz

DS_PATH = SAMPLE_DIR / "sample-01-slew90-L05.toml"
LOG_05 = str(SAMPLE_DIR / "sample-01-slew90-L05.csv")
LOG_12 = str(SAMPLE_DIR / "sample-02-slew90-L12.csv")
OPTIONS = ReplayOptions(backend="mujoco")


@functools.cache
def datasheet():
    return load_datasheet(DS_PATH)


@functools.cache
def objective(*logs: str) -> ReplayObjective:
    return ReplayObjective(datasheet(), logs, OPTIONS)


@functools.cache
def evaluated(logs: tuple[str, ...], params: tuple[tuple[str, float], ...] = ()):
    return objective(*logs)(dict(params))


def _main(doc, log_name, signal):
    """The strongest-weighted recorded component of ``signal`` in a components document."""
    log = next(d for d in doc["logs"] if d["log"] == log_name)
    return max((m for m in log["matches"] if m["signal"] == signal), key=lambda m: m["weight"])


def test_ballpark_swing_is_too_fast_by_the_issue_figure():
    # The issue states sample-01's slew_dp swing: 0.1541 Hz recorded, 0.168 Hz
    # for the ballpark datasheet. The objective must see the same.
    fid, doc = evaluated((LOG_05,))
    m = _main(doc, "sample-01-slew90-L05.csv", "slew_dp")
    assert m["f_real_hz"] == pytest.approx(0.1541, abs=5e-4)
    assert m["f_sim_hz"] == pytest.approx(0.168, abs=1e-3)
    # A 9 % error on components carrying ~all the weight: FID ~ (1 - 0.09)^2 ~ 0.83 ... 0.87.
    assert 0.80 < fid < 0.90
    weights = [m["weight"] for m in doc["logs"][0]["matches"]]
    assert math.fsum(weights) == pytest.approx(1.0, abs=1e-12)


def test_longer_pendulum_lowers_the_swing_as_the_closed_form_says():
    """Moving the centre of mass down by 20 % changes the simulated swing frequency
    by the ratio the double-pendulum reference predicts.

    The twin's free swing agrees with the closed form to ~2e-4
    (tests/test_free_swing.py); a ratio at one rope length cancels most of
    what is common, so 0.3 % leaves room for the ESPRIT estimate (~0.1 % on
    these records) and the carriage's small motion in the replay."""
    ds = datasheet()
    c0 = ds.grab.com_below_attachment_m
    _, base = evaluated((LOG_05,))
    _, longer = evaluated((LOG_05,), (("grab.com_below_attachment_m", 1.2 * c0),))
    g = ds.grab
    # Tangential swing turns the grab about the radial axis: box inertia about x.
    inertia_x = g.inertia_scale * g.mass_kg * (g.width_m**2 + g.height_m**2) / 12.0
    rope_mu = ds.cable.ropes * ds.cable.linear_density_kg_m

    def f_ref(c):
        return swing_frequencies_hz(HangingGrab(5.0, rope_mu, g.mass_kg, c, inertia_x), 1)[0]

    expected = f_ref(1.2 * c0) / f_ref(c0)
    got = _main(longer, "sample-01-slew90-L05.csv", "grab_tangential")["f_sim_hz"] / _main(
        base, "sample-01-slew90-L05.csv", "grab_tangential")["f_sim_hz"]
    assert expected < 0.97  # the check is not trivial: a 20 % longer arm is a 4 % slower swing
    assert got == pytest.approx(expected, rel=3e-3)


def test_several_logs_combine_by_the_mean_of_their_fids():
    fid_both, doc = evaluated((LOG_05, LOG_12))
    fid_05, _ = evaluated((LOG_05,))
    per_log = {d["log"]: d["fid"] for d in doc["logs"]}
    assert per_log["sample-01-slew90-L05.csv"] == pytest.approx(fid_05, abs=1e-12)  # replays are deterministic
    assert fid_both == pytest.approx(0.5 * (per_log["sample-01-slew90-L05.csv"] + per_log["sample-02-slew90-L12.csv"]),
                                     abs=1e-12)
    assert per_log["sample-02-slew90-L12.csv"] != pytest.approx(fid_05, abs=1e-3)


def test_pickled_objective_carries_no_cache_and_gives_the_same_fid():
    obj = objective(LOG_05)
    obj.recorded()  # fills the cache
    blob = pickle.dumps(obj)
    assert len(blob) < 20_000  # paths and settings only, not 8000-row logs
    clone = pickle.loads(blob)
    assert clone == obj and clone._recorded == {}
    fid, _ = clone({})
    assert fid == evaluated((LOG_05,))[0]


def test_keys_the_ideal_drives_do_not_read_leave_the_replay_unchanged():
    # Raising every FMU-only value by half with ideal drives must give the identical
    # simulated log: that is the claim that lets the command drop those factors.
    ds = datasheet()
    values = flat_values(ds)
    unused = sorted(k for k in keys_unused_by("none") if not k.startswith("upper_carriage."))
    changed = {k: 1.5 * values[k] for k in unused}
    # Keep the datasheet's own ordering supply <= relief valid for the luff drive.
    changed["luff_drive.supply_pressure_pa"] = values["luff_drive.supply_pressure_pa"]
    changed["luff_drive.relief_pressure_pa"] = 1.5 * values["luff_drive.relief_pressure_pa"]
    fid_changed, doc_changed = evaluated((LOG_05,), tuple(sorted(changed.items())))
    fid, doc = evaluated((LOG_05,))
    assert fid_changed == fid and doc_changed == doc
    assert {f.key for f in factors_unused_by(default_factors(ds), "none")} == {
        "slew_drive.bulk_modulus_pa", "slew_drive.line_volume_m3",
        "luff_drive.bulk_modulus_pa", "luff_drive.line_volume_m3",
        "upper_carriage.slew_inertia_kg_m2", "upper_carriage.slew_friction_nm", "upper_carriage.slew_damping_nm_s",
    }
    assert factors_unused_by(default_factors(ds), "full") == ()
    assert {f.key for f in factors_unused_by(default_factors(ds), "slew")} == {
        "luff_drive.bulk_modulus_pa", "luff_drive.line_volume_m3"}
    # Scoring the pressure's gain too, the carriage's keys count (below).
    assert {f.key for f in factors_unused_by(default_factors(ds), "none", terms=("fid", "gain"))} == {
        "slew_drive.bulk_modulus_pa", "slew_drive.line_volume_m3",
        "luff_drive.bulk_modulus_pa", "luff_drive.line_volume_m3"}


def test_the_slew_rings_friction_counts_where_the_ring_sticks_or_the_gain_is_scored():
    """With an ideal slew drive the carriage follows the log. On the sliding
    (regularised) ring 1.5 times the friction leaves the FID within 1e-4 and
    moves the pressure per metre of swing a little; on a ring that sticks it
    moves both, so the carriage's factors count there, or wherever the gain
    is scored."""
    from grabtwin.io.datasheet import with_values

    ds = datasheet()
    friction = ds.upper_carriage.slew_friction_nm
    sticking = with_values(ds, {"upper_carriage.slew_friction_stiffness_nm_rad": 1e8})
    figures = {}
    for name, sheet in (("sliding", ds), ("sticking", sticking)):
        replay = ReplayObjective(sheet, (LOG_05,), OPTIONS, terms=("fid", "gain"))
        for factor in (1.0, 1.5):
            _, doc = replay({"upper_carriage.slew_friction_nm": factor * friction})
            log = doc["logs"][0]
            figures[name, factor] = (log["fid"], log["swing"]["tangential"]["gain_ratio"])
    # Measured: sliding FID +1.9e-5, gain 2.177 -> 2.191 (+0.64 %); sticking
    # FID 0.8489 -> 0.8452, gain 2.452 -> 2.273 (-7.3 %).
    (fid1, gain1), (fid2, gain2) = figures["sliding", 1.0], figures["sliding", 1.5]
    assert abs(fid2 - fid1) < 1e-4 and 0.002 < gain2 / gain1 - 1.0 < 0.02
    (fid1, gain1), (fid2, gain2) = figures["sticking", 1.0], figures["sticking", 1.5]
    assert abs(fid2 - fid1) > 1e-3 and gain2 / gain1 - 1.0 < -0.03
    carriage = {"upper_carriage.slew_inertia_kg_m2", "upper_carriage.slew_friction_nm",
                "upper_carriage.slew_damping_nm_s"}
    assert not carriage & keys_unused_by("none", sticking_ring=True)
    assert not carriage & {f.key for f in factors_unused_by(default_factors(sticking), "none", sticking_ring=True)}


def test_the_carriage_cannot_move_the_fidelity_with_an_ideal_slew_drive():
    # The carriage follows the log kinematically: its inertia, friction and
    # damping at 1.6x leave every frequency within 0.1 %, so the fidelity
    # within 2 * 0.001 of the ballpark's (FID = sum P (1 - df)^2).
    values = flat_values(datasheet())
    changed = tuple(sorted((k, 1.6 * values[k]) for k in keys_unused_by("none") if k.startswith("upper_carriage.")))
    assert abs(evaluated((LOG_05,), changed)[0] - evaluated((LOG_05,))[0]) < 2e-3


def test_invalid_values_fail_the_run_with_the_datasheet_error():
    obj = objective(LOG_05)
    too_low = datasheet().grab.height_m * 1.1  # centre of mass below the grab's bottom
    with pytest.raises(DatasheetError, match="com_below_attachment_m"):
        obj({"grab.com_below_attachment_m": too_low})
    result = _Evaluate(obj)(_Task("doe", 0, {"grab.com_below_attachment_m": too_low}))
    assert result.status == "failed" and "com_below_attachment_m" in result.error


def test_a_model_the_replay_cannot_run_is_a_failed_run_naming_the_log():
    # A rope 1000x stiffer needs a step < 2 ms: the replay refuses the model.
    obj = objective(LOG_05)
    with pytest.raises(ObjectiveError, match="sample-01-slew90-L05.csv: replay failed.*timestep"):
        obj({"cable.axial_stiffness_n": 1000 * datasheet().cable.axial_stiffness_n})


def test_a_log_without_free_swing_is_refused_when_the_objective_is_built(tmp_path):
    # Only the first 20 s: the slew is still running, no free segment.
    lines = Path(LOG_05).read_text().splitlines()
    header = [l for l in lines if l.startswith("#") or not l[:1].isdigit()]
    data = [l for l in lines if l[:1].isdigit()][:2000]
    short = tmp_path / "moving.csv"
    short.write_text("\n".join(header + data) + "\n")
    with pytest.raises(ValueError, match="moving.csv: cannot analyse the recorded log"):
        ReplayObjective(datasheet(), (str(short),), OPTIONS).recorded()


def test_objective_needs_logs():
    with pytest.raises(ValueError, match="at least one"):
        ReplayObjective(datasheet(), (), OPTIONS)
    with pytest.raises(TypeError, match="single path"):
        ReplayObjective(datasheet(), LOG_05, OPTIONS)


def test_the_keys_an_fmu_reads_come_from_its_mapping_supplier_or_ours(tmp_path):
    """The calibration's inverse (which keys a replay cannot see) reads each
    FMU's keys from the mapping in use. The bridge tests' supplier slew FMU
    maps no leakage, relief, rated pressure drop or spool time constant: the
    first two are then read by nothing (the twin's effort loop reads the
    other two for its gains), with the drive an FMU or not."""
    from test_fmu_bridge_coupling import SLEW_MAPPING

    from grabtwin.calibrate.objective import fmu_datasheet_keys
    from grabtwin.fmu_bridge import builtin_mapping_path, load_mapping
    from grabtwin.twin.drives import FmuMappings

    supplier = tmp_path / "supplier_slew.toml"
    supplier.write_text(SLEW_MAPPING.format(fmu="supplier_slew.fmu", rate_sign="", effort_sign=""), encoding="utf-8")
    fmus = FmuMappings(slew=supplier)
    ours = set(load_mapping(builtin_mapping_path("slew_drive")).datasheet_keys)
    theirs = set(load_mapping(supplier).datasheet_keys)
    assert fmu_datasheet_keys("slew") == ours and fmu_datasheet_keys("slew", fmus) == theirs
    assert ours - theirs == {"slew_drive.leakage_m3_s_pa", "slew_drive.relief_pressure_pa",
                             "slew_drive.valve_rated_dp_pa", "slew_drive.valve_time_constant_s"}
    luff_only = keys_unused_by("slew")  # ideal luff drive: its FMU-only keys
    assert all(k.startswith("luff_drive.") for k in luff_only)
    for hydraulics, luff in (("slew", luff_only), ("full", frozenset())):
        assert keys_unused_by(hydraulics, fmus) == luff | {"slew_drive.leakage_m3_s_pa",
                                                           "slew_drive.relief_pressure_pa"}
        assert keys_unused_by(hydraulics) == luff  # ours reads them all
    # Ideal drives read no FMU's keys but the pressure equivalents': the same either way.
    assert keys_unused_by("none", fmus) == keys_unused_by("none")
    # The default factors hold no leakage or relief: all of them stay with this FMU.
    assert factors_unused_by(default_factors(datasheet()), "full", fmus) == ()
