"""The compiled loop for ideal drives (grabtwin.twin.kernel) against its
Python reference: bit-identical on both engines, with hoisting and with
several rope segments (bending damping on), across call boundaries and when
switching between the two; and the fallback where no compiler is found."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest

from grabtwin.io.datasheet import with_values
from grabtwin.model.parameters import (
    ModelOptions,
    luff_inertia_about_pivot_kg_m2,
    slew_inertia_about_axis_kg_m2,
    static_luff_torque_nm,
)
from grabtwin.twin import kernel
from grabtwin.twin.controller import Pid
from grabtwin.twin.drives import tracking_gains_for
from grabtwin.twin.drives import TorqueDrive
from grabtwin.twin.core import run_steps
from grabtwin.twin.kernel import IdealLoop
from grabtwin.twin.machine import Twin

DT = 2e-3
LUFF0 = 0.6


def _setup(ds, backend, segments, length=15.0):
    twin = Twin(ds, length, backend=backend, timestep_s=DT, options=ModelOptions(segments=segments))
    twin.place(0.05, LUFF0, swing_rad=(0.02, -0.03))
    m = twin.model
    slew_gains, luff_gains = tracking_gains_for(ds, m, LUFF0, 1.0, "none")
    slew, luff = Pid(slew_gains, DT), Pid(luff_gains, DT)
    return twin, slew, luff


def _refs(n, hoist, length=15.0):
    t = np.arange(n) * DT
    refs = np.empty((n, 5))
    refs[:, 0] = 0.05 + 0.2 * np.sin(0.5 * t)
    refs[:, 1] = 0.1 * np.cos(0.5 * t)
    refs[:, 2] = LUFF0 + 0.05 * np.sin(0.3 * t)
    refs[:, 3] = 0.015 * np.cos(0.3 * t)
    refs[:, 4] = length - 0.4 * t if hoist else length
    if not hoist:
        refs[::7, 4] = np.nan  # NaN: leave the rope as it is
    return refs


def _counts(n):
    counts = np.zeros(n, np.int64)
    counts[::5] = 1
    counts[3] = 2  # a step may carry several rows
    return counts


def run_python(twin, slew_pid, luff_pid, refs, counts, out):
    """The core's own loop with ideal drives: the reference."""
    extra = np.empty((len(out), 2))
    run_steps(twin, TorqueDrive(slew_pid), TorqueDrive(luff_pid), refs, np.asarray(counts, np.int64), out, extra,
              t0=0.0)


@pytest.fixture(scope="module")
def ds():
    from conftest import sample

    return sample("sample-01-slew90-L05")[0]


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
@pytest.mark.parametrize("segments", [1, 3])
@pytest.mark.parametrize("hoist", [False, True], ids=["hold-length", "hoisting"])
@pytest.mark.parametrize("boom", ["rigid", "compliant", "sticking ring"])
def test_compiled_loop_is_bit_identical_to_the_python_loop(ds, backend, segments, hoist, boom):
    assert kernel.compiled_library() is not None  # gcc is here: the loop must build
    if boom == "compliant":
        ds = with_values(ds, {"boom.lateral_stiffness_n_m": 3.2e5})
    if boom == "sticking ring":  # the rigid boom on a slew ring that sticks (forces.dahl_friction_nm)
        ds = with_values(ds, {"upper_carriage.slew_friction_stiffness_nm_rad": 1e8})
    n = 1500
    refs, counts = _refs(n, hoist), _counts(n)
    py, c = _setup(ds, backend, segments), _setup(ds, backend, segments)
    assert IdealLoop.available(c[0], TorqueDrive(c[1]), TorqueDrive(c[2]))
    assert c[0]._bending == (segments >= 2)
    assert (c[0].i_lateral >= 0) == (boom == "compliant")
    loop = IdealLoop(c[0], TorqueDrive(c[1]), TorqueDrive(c[2]))
    rows_py, rows_c = np.empty((counts.sum(), 10)), np.full((counts.sum(), 10), np.nan)
    cuts = [0, 1, 700, 1100, n]  # call boundaries, one of a single step
    for a, b in zip(cuts[:-1], cuts[1:]):
        r0, r1 = counts[:a].sum(), counts[:b].sum()
        run_python(py[0], py[1], py[2], refs[a:b], counts[a:b], rows_py[r0:r1])
        loop.run(refs[a:b], counts[a:b], rows_c[r0:r1])
    assert np.all(np.isfinite(rows_py))
    np.testing.assert_array_equal(rows_c, rows_py)
    sp, sc = py[0].read(), c[0].read()
    assert sp.q == sc.q and sp.qd == sc.qd
    np.testing.assert_array_equal(sp.omega, sc.omega)
    assert (py[1].integral, py[2].integral) == (c[1].integral, c[2].integral)
    assert (py[0].stretch_rest_m, py[0].stiffness_n_m, py[0].paid_out_m) == \
        (c[0].stretch_rest_m, c[0].stiffness_n_m, c[0].paid_out_m)
    assert (py[0].ring_friction_nm, py[0].ring_angle_rad) == (c[0].ring_friction_nm, c[0].ring_angle_rad)
    if boom == "sticking ring":  # the ring slid: its torque is at the breakaway's
        assert abs(py[0].ring_friction_nm) == pytest.approx(ds.upper_carriage.slew_friction_nm, rel=1e-6)
    np.testing.assert_array_equal(py[0].grab_com(), c[0].grab_com())
    if hoist:
        assert c[0].paid_out_m < 15.0 - 1.1
    if boom == "compliant":  # the slewing carriage bent the boom: the spring was in the loop
        assert abs(sp.q[py[0].i_lateral]) > 1e-4  # 1.6e-3 rad: the tip 29 mm aside
    # Switching loops at a call boundary changes nothing either.
    more = _refs(n + 400, hoist)[n:].copy()
    extra_py, extra_c = np.empty((80, 10)), np.empty((80, 10))
    cnt = np.zeros(400, np.int64)
    cnt[::5] = 1
    run_python(py[0], py[1], py[2], more, cnt, extra_py)
    run_python(c[0], c[1], c[2], more[:200], cnt[:200], extra_c[:40])
    loop.run(more[200:], cnt[200:], extra_c[40:])
    np.testing.assert_array_equal(extra_c, extra_py)
    for t in (py[0], c[0]):
        t.backend.check()
        t.close()


def test_mujoco_grab_is_read_at_the_state_of_its_joints(ds):
    """mj_step leaves the body poses at the state it started from; grab_com
    must give the pose of the state now (as PyBullet does)."""
    twin, slew, luff = _setup(ds, "mujoco", 1)
    for _ in range(50):
        state = twin.read()
        twin.step(state, slew(state.q[0], state.qd[0], 0.05, 0.0), 0.0)
    b = twin.backend
    fresh = copy.copy(b.data)
    mujoco.mj_forward(b.model, fresh)
    np.testing.assert_array_equal(twin.grab_com(), fresh.xipos[mujoco.mj_name2id(b.model, mujoco.mjtObj.mjOBJ_BODY,
                                                                                      "grab")])
    twin.close()


def test_no_compiler_and_no_cache_means_the_python_loop(ds, tmp_path, monkeypatch):
    empty = tmp_path / "no-compiler-bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.setenv("GRABTWIN_CACHE_DIR", str(tmp_path / "empty-cache"))
    kernel.compiled_library.cache_clear()
    try:
        twin, slew, luff = _setup(ds, "pybullet", 1)
        assert not IdealLoop.available(twin, TorqueDrive(slew), TorqueDrive(luff))
        with pytest.raises(RuntimeError):
            IdealLoop(twin, slew, luff)
        twin.close()
    finally:
        monkeypatch.undo()
        kernel.compiled_library.cache_clear()
    assert kernel.compiled_library() is not None


def test_a_built_cache_needs_no_compiler(ds, tmp_path, monkeypatch):
    # The onboard PC may carry no gcc: the loop built once is found by its
    # source's key alone.
    monkeypatch.setenv("GRABTWIN_CACHE_DIR", str(tmp_path / "cache"))
    kernel.compiled_library.cache_clear()
    try:
        assert kernel.compiled_library() is not None  # built with gcc
        empty = tmp_path / "no-compiler-bin"
        empty.mkdir()
        monkeypatch.setenv("PATH", str(empty))
        kernel.compiled_library.cache_clear()
        assert kernel.compiled_library() is not None
        twin, slew, luff = _setup(ds, "mujoco", 1)
        assert IdealLoop.available(twin, TorqueDrive(slew), TorqueDrive(luff))
        twin.close()
    finally:
        monkeypatch.undo()
        kernel.compiled_library.cache_clear()


def test_only_ideal_drives_are_taken(ds):
    twin, slew, luff = _setup(ds, "mujoco", 1)

    class Hydraulic(TorqueDrive):
        hydraulic = True

    assert not IdealLoop.available(twin, Hydraulic(slew), TorqueDrive(luff))
    assert IdealLoop.available(twin, slew, luff)
    twin.close()
