"""Fidelity beyond the frequency (grabtwin.calibrate.swing_fidelity): the
swing's pressure per metre of grab motion and its damping ratio, recorded
against simulated, in the objective's document, result.json and the table."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from conftest import SAMPLE_DIR, replayed, sample

from grabtwin.calibrate.api import CalibrateInputError, calibrate, objective_terms
from grabtwin.calibrate.objective import ReplayObjective, TermUnavailable
from grabtwin.calibrate.swing_fidelity import ZETA_SCALE_FLOOR, compare_swing, swing_figures
from grabtwin.spectra import longest_free_segment, signal_components
from grabtwin.spectra.components import Component
from grabtwin.twin.replay import ReplayOptions

CLI = [sys.executable, "-m", "grabtwin.cli"]


def comp(f, a, zeta=0.005):
    return Component(frequency_hz=f, amplitude=a, damping_ratio=zeta, snr_db=40.0)


RECORDED = {
    "grab_tangential": [comp(0.150, 0.40, 0.006)],
    # the radial swing 1.7 % above leaks into slew_dp and is stronger: not the tangential's pressure
    "slew_dp": [comp(0.1505, 2.0e6, 0.006), comp(0.1526, 3.0e6), comp(1.0, 5.0e6)],
    "grab_radial": [comp(0.1526, 0.20, 0.0005)],
    "luff_piston": [comp(0.1526, 3.0e5, 0.0005)],
}


def test_the_gain_is_the_pressure_at_the_swing_over_the_grab_motion():
    figs = swing_figures(RECORDED)
    t, r = figs["tangential"], figs["radial"]
    assert (t.source, t.pressure_signal, t.freq_hz, t.zeta) == ("grab_tangential", "slew_dp", 0.150, 0.006)
    assert t.pressure_per_m == pytest.approx(2.0e6 / 0.40, rel=1e-12)
    assert r.pressure_per_m == pytest.approx(3.0e5 / 0.20, rel=1e-12)


def test_without_grab_sensors_the_swing_is_read_from_the_pressure_on_both_sides():
    recorded = {k: v for k, v in RECORDED.items() if not k.startswith("grab_")}
    figs = swing_figures(recorded)
    # slew_dp's strongest component is the 1 Hz one: without the grab's motion
    # the pressure's own strongest component is the swing it sees
    assert figs["tangential"].source == "slew_dp" and figs["tangential"].pressure_per_m is None
    cmp = compare_swing(recorded, RECORDED)  # the simulation has its grab: still read as the recording is
    assert cmp.sim["tangential"].source == "slew_dp"
    assert cmp.gain_fidelity is None and cmp.decay_fidelity is not None


def test_the_scores_have_the_fid_form():
    sim = {
        "grab_tangential": [comp(0.151, 0.50, 0.0045)],
        "slew_dp": [comp(0.151, 0.50 * 1.1 * 5.0e6, 0.0045)],  # 10 % too much pressure per metre
        "grab_radial": [comp(0.1525, 0.30, 0.0015)],
        "luff_piston": [comp(0.1525, 0.30 * 3.0 * 1.5e6)],  # three times: the error saturates at 1
    }
    cmp = compare_swing(RECORDED, sim)
    assert cmp.gain_fidelity == pytest.approx(((1 - 0.1) ** 2 + 0) / 2, rel=1e-9)
    # tangential: 0.0015 off 0.006 -> 0.25; radial: 0.001 off 0.0005, scaled by the floor -> 0.5
    assert ZETA_SCALE_FLOOR == 0.002
    assert cmp.decay_fidelity == pytest.approx(((1 - 0.25) ** 2 + (1 - 0.5) ** 2) / 2, rel=1e-9)
    rows = cmp.rows()
    assert rows["tangential"]["gain_ratio"] == pytest.approx(1.1, rel=1e-12)
    # a simulated direction without a component at the swing counts in full
    lost = compare_swing(RECORDED, {**sim, "slew_dp": [comp(0.40, 1e6)]})
    assert lost.gain_fidelity == pytest.approx(0.0, abs=1e-15)
    assert lost.rows()["tangential"]["pressure_per_m_sim"] is None


@pytest.mark.parametrize("name, excess", [("sample-01-slew90-L05", 0.017), ("sample-02-slew90-L12", 0.027)])
def test_the_twins_gain_is_the_grabs_momentum_on_the_boom_tip(name, excess):
    """With ideal drives the slew drive's pressure per metre of tangential grab
    swing is, by the hanging system's momentum balance, the boom tip's radius
    times m w^2, converted by the drive's displacement, gear and efficiency.
    Measured +1.7 % (5 m) and +2.7 % (12 m) above it on both engines: the
    carriage follows the torque a little under the tracking loop and the ropes
    carry momentum of their own, neither in the reference; the bound is 1 %
    beyond the measured excess, while a wrong conversion (one motor, the
    efficiency on the wrong side) is 14-100 % off."""
    ds, log = sample(name)
    segment = longest_free_segment(log.columns)
    figs = {}
    for backend in ("pybullet", "mujoco"):
        sim = replayed(name, backend).columns
        comps = signal_components(sim, ["slew_dp", "grab_tangential"], segment=segment)
        figs[backend] = swing_figures(comps)["tangential"]
        luff = float(sim["luff_angle"][(sim["time"] >= segment[0]) & (sim["time"] <= segment[1])].mean())
    g = figs["pybullet"]
    assert figs["mujoco"].pressure_per_m == pytest.approx(g.pressure_per_m, rel=1e-6)
    radius = ds.boom.pivot_radius_m + ds.boom.length_m * math.cos(luff)
    torque_per_m = radius * ds.grab.mass_kg * (2 * math.pi * g.freq_hz) ** 2
    sd = ds.slew_drive
    reference = 2 * math.pi * torque_per_m / (sd.motors * sd.motor_displacement_m3 * sd.gear_ratio * sd.mech_efficiency)
    assert 0.0 < g.pressure_per_m / reference - 1.0 < excess + 0.01, (g.pressure_per_m, reference)


def test_the_objective_document_carries_the_swing_beside_the_fid():
    ds, _ = sample("sample-01-slew90-L05")
    log = str(SAMPLE_DIR / "sample-01-slew90-L05.csv")
    plain = ReplayObjective(ds, (log,), ReplayOptions(backend="mujoco"))
    fid, doc = plain({})
    entry = doc["logs"][0]
    assert doc["terms"] == ["fid"] and fid == entry["fid"] == entry["score"]
    assert all(m["a_real"] > 0 for m in entry["matches"])
    tangential = entry["swing"]["tangential"]
    # what the issue measured on sample-01 at the ballpark datasheet: the twin's
    # pressure per metre about twice the recorded one, its swing decaying far slower
    assert tangential["pressure_per_m_real"] == pytest.approx(52.0e5, rel=0.01)
    assert 2.0 < tangential["gain_ratio"] < 2.4
    assert tangential["zeta_real"] == pytest.approx(0.0064, abs=5e-4) and tangential["zeta_sim"] < 0.001
    both = ReplayObjective(ds, (log,), ReplayOptions(backend="mujoco"), terms=("fid", "gain", "decay"))
    score, doc2 = both({})
    e2 = doc2["logs"][0]
    assert e2["fid"] == pytest.approx(fid, abs=1e-12)
    assert score == pytest.approx((e2["fid"] + e2["gain_fidelity"] + e2["decay_fidelity"]) / 3, rel=1e-12)


def test_objective_terms_are_checked():
    assert objective_terms("fid+decay") == ("fid", "decay")
    for bad in ("gain", "fid+speed", "fid+gain+gain", "", "decay+fid"):
        with pytest.raises(CalibrateInputError, match="--objective must be fid"):
            objective_terms(bad, "--objective")
    with pytest.raises(ValueError, match="terms must be distinct names"):
        ReplayObjective(sample("sample-01-slew90-L05")[0], ("x.csv",), ReplayOptions(), terms=("fid", "size"))


def test_gain_needs_the_grab_sensors(tmp_path):
    """A log without grab_x/grab_y cannot give the pressure per metre: the
    command refuses before any run, naming the log and what it lacks."""
    from grabtwin.io.machine_log import read_log, write_log

    log = read_log(SAMPLE_DIR / "sample-01-slew90-L05.csv")
    bare = tmp_path / "no-grab.csv"
    write_log(bare, {k: v for k, v in log.columns.items() if not k.startswith("grab_")})
    ds = sample("sample-01-slew90-L05")[0]
    with pytest.raises(TermUnavailable, match="needs grab_x and grab_y"):
        ReplayObjective(ds, (str(bare),), ReplayOptions(), terms=("fid", "gain")).recorded()
    ReplayObjective(ds, (str(bare),), ReplayOptions(), terms=("fid", "decay")).recorded()  # the pressures decay
    done = subprocess.run([*CLI, "calibrate", str(SAMPLE_DIR / "sample-01-slew90-L05.toml"), str(bare),
                           "--out", str(tmp_path / "out"), "--objective", "fid+gain"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    err = done.stderr.strip().splitlines()
    assert len(err) == 1 and str(bare) in err[0] and "'gain'" in err[0] and "grab_x and grab_y" in err[0], err
    assert not (tmp_path / "out" / "runs.sqlite").exists()


def test_result_json_and_the_table_report_gain_and_decay(tmp_path):
    """A short calibration on the objective with all three terms: result.json
    holds the FID (of the chosen run, not the objective's value), both
    fidelities before and after, per component amplitudes and damping, the
    swing rows; the printed table shows them. The terms go into the store's
    key: the same directory with another objective is refused, not resumed."""
    ds_path = SAMPLE_DIR / "sample-01-slew90-L05.toml"
    log = SAMPLE_DIR / "sample-01-slew90-L05.csv"
    res = calibrate(ds_path, [log], tmp_path, runs=3, refine=0, workers=1, objective="fid+gain+decay")
    r = json.loads((tmp_path / "result.json").read_text())
    assert r["objective"]["terms"] == ["fid", "gain", "decay"] and r["settings"]["objective"] == "fid+gain+decay"
    assert r["objective"]["value"] == pytest.approx((r["fid"] + r["gain_fidelity"] + r["decay_fidelity"]) / 3)
    assert res.fid == r["fid"] and r["fid_design_best"] is None
    # The ballpark's, as with the FID objective (0.8497 with the boom rigid,
    # 0.8503 at the lateral stiffness factor's stiff end, where it starts).
    assert r["fid_initial"] == pytest.approx(0.8503, abs=5e-4)
    assert {s["direction"] for s in r["swing"]} == {"tangential", "radial"}
    assert all(c["zeta_real"] is not None for c in r["components"] if c["signal"].startswith("grab_"))
    # Beside each tracked decay, the twin's own, held at rest (tests/test_hold_at_rest.py): a swing that
    # hardly decays, its energy taken only by the boom's hinge damping and the held carriage's small
    # give (measured 2.3e-4 and 4.9e-4
    # here, the boom at 1.1e5 N/m, against 0.0094 and 0.0032 tracked; 1.5e-4 and -5.6e-5 at the
    # main job's stiffer 2.3e5 N/m).
    assert all(-1e-4 < s["zeta_sim_at_rest"] < 1e-3 for s in r["swing"]), r["swing"]
    tangential = next(s for s in r["swing"] if s["direction"] == "tangential")
    assert tangential["zeta_sim_at_rest"] < 0.1 * tangential["zeta_sim"]
    with pytest.raises(CalibrateInputError, match="Call again with fresh=True"):
        calibrate(ds_path, [log], tmp_path, runs=3, refine=0, workers=1)
    from grabtwin.calibrate.report import summary_text

    text = summary_text(r, res.factors)
    assert "gain fidelity" in text and "decay fidelity" in text and "objective fid+gain+decay" in text
    assert "tangential (grab_tangential)" in text and "52.0 (slew_dp)" in text
    head = next(line for line in text.splitlines() if line.startswith("swing "))
    assert "zeta sim calibrated  at rest" in head
