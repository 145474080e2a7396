"""The boom that bends sideways, calibrated (issue #12, frequencies): on the
5 m sample with the grab's centre of mass and inertia and the boom's
sideways stiffness as factors, the twin predicts both swing directions at
12 m and 8 m within 0.5 %, where the rigid boom left the radial swing
1.3-1.9 % off (tests/test_calibrate_acceptance.py holds that calibration).

The main job itself (grabtwin.calibrate with its defaults: four factors,
the boom's sideways stiffness among them, 40 design runs + 40 refinement
evaluations, MuJoCo, 2 workers; ~25 s): smaller designs (12 + 16, 20 + 24
runs over the three swing factors) stopped at FID 0.983-0.987 with the
radial swing 0.6-1.1 % off at the other lengths."""

from __future__ import annotations

import pytest
from conftest import SAMPLE_DIR
from test_calibrate_acceptance import _main_components

from grabtwin.calibrate.api import calibrate
from grabtwin.calibrate.objective import ReplayObjective
from grabtwin.io.datasheet import load_datasheet
from grabtwin.twin.replay import ReplayOptions

DS = SAMPLE_DIR / "sample-01-slew90-L05.toml"
OPTIONS = ReplayOptions(backend="mujoco")
SIGNALS = ("slew_dp", "grab_tangential", "luff_piston", "grab_radial")
# The README's figures (deterministic: the design, the refinement and the
# engine are): the ballpark at the lateral stiffness factor's stiff end, and
# the calibrated FID.
INITIAL_FID, CALIBRATED_FID = 0.8503, 0.9968
# Measured at 12 m and 8 m: +0.23 % (grab_radial, 8 m) at most, -0.06 ..
# +0.23 % over the four signals; bound 0.5 %, issue #12's figure (2.2x).
PREDICTION_TOLERANCE = 0.005


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    return calibrate(DS, [SAMPLE_DIR / "sample-01-slew90-L05.csv"], tmp_path_factory.mktemp("boom"), workers=2)


def test_the_calibrated_boom_fits_both_swing_directions(calibrated):
    params = calibrated.parameters
    print(f"\nFID {calibrated.fid_initial:.4f} -> {calibrated.fid:.4f} at {params}")
    assert calibrated.fid_initial == pytest.approx(INITIAL_FID, abs=5e-4)
    assert calibrated.fid == pytest.approx(CALIBRATED_FID, abs=5e-4) and calibrated.fid >= 0.99
    bands = {f.key: f for f in calibrated.factors}
    # The stiffness is found inside its band, not at an end, and the grab's
    # centre of mass comes out less deep than the rigid boom's 4.73 m (0.915
    # of the band's top): measured 4.30 m, 0.83 of it.
    lateral = bands["boom.lateral_stiffness_n_m"]
    assert 1.5 * lateral.low < params[lateral.key] < 0.5 * lateral.high
    com = bands["grab.com_below_attachment_m"]
    assert params[com.key] < 0.9 * com.high
    written = load_datasheet(calibrated.datasheet_path)
    assert written.boom.lateral_stiffness_n_m == params[lateral.key]


def test_the_reports_say_the_datasheet_left_the_boom_out(calibrated):
    """The stiffness had no datasheet value: its initial is the band's start,
    and neither report shows a ratio or a change against it."""
    from grabtwin.commissioning.report import build_report

    (entry,) = [f for f in calibrated.result["factors"] if f["key"] == "boom.lateral_stiffness_n_m"]
    assert entry["start"] == 1e7 == calibrated.initial_parameters[entry["key"]]
    row = next(line for line in calibrated.summary().splitlines() if line.startswith("boom.lateral_stiffness_n_m"))
    assert row.split()[1:4] == ["1e+07*", f"{calibrated.parameters[entry['key']]:.6g}", "-"]
    assert "* the datasheet leaves this key out" in calibrated.summary()
    html, _ = build_report([calibrated.out_dir])
    assert "not in the datasheet; searched from 1e+07" in html


@pytest.mark.parametrize("target", ["sample-02-slew90-L12", "sample-03-luff-slew-L08"])
def test_calibrated_on_5m_predicts_both_directions_at_another_length(calibrated, target):
    ds = load_datasheet(calibrated.datasheet_path)
    _, doc = ReplayObjective(ds, (str(SAMPLE_DIR / f"{target}.csv"),), OPTIONS)({})
    predicted = _main_components(doc)
    for s in SIGNALS:
        f_real, f_sim = predicted[s]
        print(f"  {target} {s:16s} recorded {f_real:.4f} Hz predicted {f_sim:.4f} Hz "
              f"({(f_sim / f_real - 1) * 100:+.2f} %)")
    for s in SIGNALS:
        f_real, f_sim = predicted[s]
        assert abs(f_sim / f_real - 1.0) <= PREDICTION_TOLERANCE, s
