"""The parts of ``grabtwin view`` that need no browser: the scene from the
URDF, the spectrum, the sources, and the command's bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import SAMPLE_DIR
from grabtwin.io.datasheet import load_datasheet
from grabtwin.model.parameters import mechanical_model, tip_position_m
from grabtwin.model.urdf import urdf_string
from grabtwin.view import panels
from grabtwin.view.scene import (GROUND_CENTRE, GROUND_HALF_M, GROUND_STEP_M, ground_lines, parse_urdf, quat_between,
                                 quat_rotate)
from grabtwin.view.source import parse_result
from grabtwin.view.spectrum import window_spectrum

DATASHEET = SAMPLE_DIR / "sample-01-slew90-L05.toml"
LOG = SAMPLE_DIR / "sample-01-slew90-L05.csv"
CLI = [sys.executable, "-m", "grabtwin.cli"]


class _Handle:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class _FakeScene:
    """The calls MachineScene makes on viser's scene, recorded."""

    def __init__(self):
        self.nodes = {}

    def _add(self, name, **kw):
        handle = _Handle(name=name, **kw)
        self.nodes[name] = handle
        return handle

    def __getattr__(self, attr):
        if attr.startswith("add_"):
            return self._add
        raise AttributeError(attr)


class _FakeServer:
    def __init__(self):
        self.scene = _FakeScene()


@pytest.fixture(scope="module")
def model():
    return mechanical_model(load_datasheet(DATASHEET), 5.0)


def test_the_urdf_parses_into_the_machines_links_and_joints(model):
    urdf = parse_urdf(urdf_string(model))
    assert urdf.root == "undercarriage"
    assert {"slew", "luff", "rope_0", "grab_hook"} <= {j.name for j in urdf.joints}
    assert urdf.links["grab"][0].geometry == "box"


@pytest.mark.parametrize("slew, luff", [(0.0, 1.1), (1.3, 0.9), (-2.0, 1.4)])
def test_the_scenes_boom_tip_is_the_models(model, slew, luff):
    from grabtwin.view.scene import MachineScene

    scene = MachineScene(_FakeServer(), urdf_string(model))
    radius, height = tip_position_m(model, luff)
    tip = scene.tip_world(slew, luff)
    assert tip == pytest.approx([radius * math.cos(slew), radius * math.sin(slew), height], abs=1e-9)


def test_the_grab_hangs_where_the_twin_has_it(model):
    from grabtwin.view.scene import MachineScene

    server = _FakeServer()
    scene = MachineScene(server, urdf_string(model))
    slew, luff = 0.4, 1.1
    tip = scene.tip_world(slew, luff)
    grab = tip + np.array([0.3, -0.2, -9.0])
    scene.update({"slew_angle": slew, "luff_angle": luff, "grab_x": grab[0], "grab_y": grab[1], "grab_z": grab[2]})
    hook = np.array(server.scene.nodes["/hanging/grab"].position)
    com = hook + quat_rotate(server.scene.nodes["/hanging/grab"].wxyz, scene.urdf.com["grab"])
    assert com == pytest.approx(grab, abs=1e-9)
    assert server.scene.nodes["/hanging/rope"].position == pytest.approx(tuple(tip))


def test_the_ground_is_a_grid_of_lines_on_z_0_under_the_machines_reach(model):
    lines = ground_lines()
    per_way = round(2 * GROUND_HALF_M / GROUND_STEP_M) + 1
    assert lines.shape == (2 * per_way, 2, 3)
    assert np.all(lines[:, :, 2] == 0.0)
    lo = np.array(GROUND_CENTRE) - GROUND_HALF_M
    hi = np.array(GROUND_CENTRE) + GROUND_HALF_M
    np.testing.assert_allclose(lines[:, :, :2].min(axis=(0, 1)), lo)
    np.testing.assert_allclose(lines[:, :, :2].max(axis=(0, 1)), hi)
    # Each line runs along x or along y, across the whole square.
    d = np.abs(lines[:, 1, :2] - lines[:, 0, :2])
    assert np.all(np.sort(d, axis=1) == [0.0, 2 * GROUND_HALF_M])
    # The boom tip's reach over the luff range lies on it, whichever way the machine slews.
    reach = max(tip_position_m(model, a)[0] for a in (model.luff_min_rad, model.luff_max_rad))
    assert reach + np.hypot(*GROUND_CENTRE) <= GROUND_HALF_M


def test_quat_between_takes_one_direction_to_the_other():
    for a, b in (((0, 0, -1), (0.1, 0.2, -1)), ((1, 0, 0), (0, 1, 0)), ((0, 0, 1), (0, 0, -1))):
        q = quat_between(a, b)
        got = quat_rotate(q, np.asarray(a, float) / np.linalg.norm(a))
        assert got == pytest.approx(np.asarray(b, float) / np.linalg.norm(b), abs=1e-12)


def test_the_spectrum_on_the_views_fixed_axis_peaks_at_the_swing_frequency():
    from grabtwin.view.spectrum import FREQ_GRID, on_grid

    t = np.arange(0.0, 60.0, 0.05)
    a = on_grid(t, 0.1 * np.sin(2 * np.pi * 0.21 * t), window_s=30.0)
    assert a.shape == FREQ_GRID.shape and np.all(np.isfinite(a))
    assert FREQ_GRID[np.argmax(a)] == pytest.approx(0.21, abs=0.01)
    assert on_grid(t[:5], t[:5], window_s=30.0) is None


def test_the_spectrum_peaks_at_the_swing_frequency():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.04, 0.06, 700))  # a live view's jittery 20 Hz
    f, a = window_spectrum(t, 0.2 * np.sin(2 * np.pi * 0.17 * t) + 0.05, window_s=30.0)
    assert f[np.argmax(a)] == pytest.approx(0.17, abs=1 / 30.0 / 2)
    assert np.max(a) == pytest.approx(0.2, rel=0.25)
    assert window_spectrum(t[:5], t[:5], window_s=30.0)[0].size == 0


def test_a_result_datagram_is_a_frame_and_junk_is_nothing():
    frame = parse_result(b'{"seq":3,"time":1.5,"status":"ok","cable_length":5,"freq_tangential":null}')
    assert frame["time"] == 1.5 and frame["cable_length"] == 5.0 and frame["status"] == "ok"
    assert math.isnan(frame["freq_tangential"])
    assert parse_result(b"\xff") is None and parse_result(b"[1]") is None


def test_the_readout_shows_estimates_only_when_a_result_has_them():
    base = {"time": 2.0, "cable_length": 5.0, "dp_slew": 1.2e6, "swing_tangential": 0.1}
    assert "estimated" not in panels.readout_text(base)
    text = panels.readout_text({**base, "est_swing_tangential": 0.09})
    assert "estimated tan 0.090 m" in text and "sim 12.00 bar" in text


BAD_SOURCES = [
    ("udp://nonsense", "udp://nonsense"),
    ("no/such/recording", "no/such/recording"),
    (str(DATASHEET), "not a machine log"),
    ("http://example.org/x", "http://example.org/x"),
]


@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory):
    """Each bad command line, run at once (each is a second of imports, and they wait on nothing)."""
    empty = tmp_path_factory.mktemp("not-a-recording")
    commands = {source: [*CLI, "view", source, "--datasheet", str(DATASHEET), "--port", "0"]
                for source, _ in BAD_SOURCES}
    commands["empty dir"] = [*CLI, "view", str(empty), "--datasheet", str(DATASHEET)]
    commands["no datasheet"] = [*CLI, "view", "udp://127.0.0.1:0"]
    procs = {k: subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k, c in commands.items()}
    done = {}
    for k, proc in procs.items():
        out, err = proc.communicate(timeout=60)
        done[k] = subprocess.CompletedProcess(commands[k], proc.returncode, out, err)
    return done


@pytest.mark.parametrize("source, needle", BAD_SOURCES)
def test_a_bad_source_is_exit_2_with_one_line_naming_it(bad_runs, source, needle):
    done = bad_runs[source]
    assert done.returncode == 2, done
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("grabtwin view: error:"), lines
    assert done.stdout == ""


def test_a_directory_that_is_no_recording_is_bad_input(bad_runs):
    done = bad_runs["empty dir"]
    assert done.returncode == 2 and "not a recording directory" in done.stderr


def test_a_live_source_needs_the_datasheet(bad_runs):
    done = bad_runs["no datasheet"]
    assert done.returncode == 2 and "--datasheet" in done.stderr


def test_the_browser_helper_says_how_to_install_chromium(monkeypatch):
    from grabtwin.view import browser

    monkeypatch.setattr(browser.shutil, "which", lambda name: None)
    with pytest.raises(browser.BrowserMissing, match="apt-get install -y chromium"):
        browser.chromium_path()
