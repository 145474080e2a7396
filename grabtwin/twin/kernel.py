"""The step loop for ideal drives in C: many physics steps per call.

With both drives ideal (the tracking PID of grabtwin.twin.controller, as
``TorqueDrive``), a step of the twin is a few multiplications around the
engine's own step; run from Python, the reads, the applies and the passive
laws cost more than the engine does. ``IdealLoop.run`` does the same steps in
C (kernel.c), calling the engine through the very connection the backend
opened, with the same IEEE operations in the same order: the results are
bit-identical to ``grabtwin.twin.core.run_steps``, the core's loop, which is
also the fallback where no compiler is found (tests/test_kernel.py).

* MuJoCo: mj_step from the libmujoco the ``mujoco`` module loaded, on its
  MjModel/MjData, with the state and force arrays as pointers into mjData.
* PyBullet: Bullet's C client API, which pybullet's extension module
  exports. Its client handles are kept in a table private to the module;
  the function that looks one up (``getPhysicsClient``) is not exported, but
  the module ships its symbol table, so its address is found from there
  (relative to an exported function of the same module) and checked against
  what pybullet itself reports before it is trusted. A build without a symbol
  table simply keeps the Python loop.

Built by gcc into the cache (``$GRABTWIN_CACHE_DIR`` or ``~/.cache/grabtwin``),
keyed by the source, the flags and the compiler, and usable from there
without a compiler (grabtwin.native), as grabtwin.fmu_bridge's exchange is.
"""

from __future__ import annotations

import ctypes
import mmap
import struct
from functools import cache
from pathlib import Path

import numpy as np

from grabtwin.model.urdf import GRAB_LINK
from grabtwin.native import cached_library
from grabtwin.twin import forces
from grabtwin.twin.controller import Pid
from grabtwin.twin.drives import TorqueDrive
from grabtwin.twin.machine import Twin

_SOURCE = Path(__file__).with_name("kernel.c")
# -ffp-contract=off: no fused multiply-add, so every operation rounds as
# Python's does; no -ffast-math for the same reason.
_FLAGS = ("-O2", "-ffp-contract=off", "-shared", "-fPIC", "-std=c99", "-Wall", "-Wextra", "-Werror")
_LIBS = ("-lm",)
OUT_WIDTH = 10

# Order of the double parameters in kernel.c (enum D_*).
(_D_FRICTION, _D_DAMPING, _D_SMOOTHING, _D_L0, _D_K0, _D_REST, _D_STIFFNESS, _D_CABLE,
 _D_KP_S, _D_KI_S, _D_KD_S, _D_DT_S, _D_INT_S, _D_G_S, _D_KP_L, _D_KI_L, _D_KD_L, _D_DT_L, _D_INT_L, _D_G_L,
 _D_K_LAT, _D_C_LAT, _D_SIGMA, _D_RING, _D_RING_Q, _D_COUNT) = range(26)

_BULLET_FUNCTIONS = (
    "b3InitStepSimulationCommand", "b3SubmitClientCommandAndWaitStatus", "b3JointControlCommandInit2",
    "b3JointControlSetDesiredForceTorque", "b3JointControlSetDesiredForceTorqueMultiDof",
    "b3RequestActualStateCommandInit", "b3RequestActualStateCommandComputeForwardKinematics",
    "b3GetJointState", "b3GetJointStateMultiDof", "b3GetLinkState", "b3GetStatusType",
)


@cache
def compiled_library():
    """The compiled loops (ctypes.CDLL), or None if they cannot be built or
    found here (grabtwin.native)."""
    target = cached_library(_SOURCE, _FLAGS, _LIBS, subdir="kernel")
    if target is None:
        return None
    try:
        lib = ctypes.CDLL(str(target))
    except OSError:
        return None
    vp, lp = ctypes.c_void_p, ctypes.c_long
    lib.grabtwin_bullet_run.argtypes = (vp, vp, vp, vp, vp, vp, vp, vp, lp)
    lib.grabtwin_bullet_run.restype = lp
    lib.grabtwin_mujoco_run.argtypes = (vp, vp, vp, vp, vp, vp, vp, vp, vp, vp, vp, lp)
    lib.grabtwin_mujoco_run.restype = lp
    return lib


# -- PyBullet: the module's own client handle ---------------------------------

def _elf_symbols(path: str, names: set[str]) -> dict[str, int]:
    """st_value of the named symbols in an ELF64 little-endian file's .symtab."""
    found: dict[str, int] = {}
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[:4] != b"\x7fELF" or mm[4] != 2 or mm[5] != 1:
            return found
        shoff, = struct.unpack_from("<Q", mm, 0x28)
        shentsize, shnum = struct.unpack_from("<HH", mm, 0x3A)
        sections = [struct.unpack_from("<IIQQQQIIQQ", mm, shoff + i * shentsize) for i in range(shnum)]
        for sh in sections:
            if sh[1] != 2:  # SHT_SYMTAB
                continue
            strtab = sections[sh[6]]
            str_off = strtab[4]
            off, size, entsize = sh[4], sh[5], sh[9]
            wanted = {n.encode(): n for n in names}
            for pos in range(off, off + size, entsize):
                st_name, _info, _other, _shndx, st_value, _size = struct.unpack_from("<IBBHQQ", mm, pos)
                if st_value == 0:
                    continue
                start = str_off + st_name
                end = mm.find(b"\0", start)
                name = wanted.get(mm[start:end])
                if name is not None:
                    found[name] = st_value
                    if len(found) == len(names):
                        return found
    return found


@cache
def _bullet_api():
    """(library, getPhysicsClient) of the loaded pybullet module, or None."""
    try:
        import pybullet as pb

        lib = ctypes.CDLL(pb.__file__)
        anchors = ("b3ConnectPhysicsDirect", "b3GetNumJoints")
        symbols = _elf_symbols(pb.__file__, {"getPhysicsClient", *anchors})
        if len(symbols) != 3:
            return None
        bases = {ctypes.cast(getattr(lib, a), ctypes.c_void_p).value - symbols[a] for a in anchors}
        if len(bases) != 1:
            return None
        get_client = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_int)(bases.pop() + symbols["getPhysicsClient"])
    except (OSError, AttributeError, ValueError, ImportError):
        return None
    lib.b3GetNumJoints.argtypes = (ctypes.c_void_p, ctypes.c_int)
    lib.b3GetNumJoints.restype = ctypes.c_int
    lib.b3GetNumBodies.argtypes = (ctypes.c_void_p,)
    lib.b3GetNumBodies.restype = ctypes.c_int
    lib.b3RequestActualStateCommandInit.argtypes = (ctypes.c_void_p, ctypes.c_int)
    lib.b3RequestActualStateCommandInit.restype = ctypes.c_void_p
    lib.b3SubmitClientCommandAndWaitStatus.argtypes = (ctypes.c_void_p, ctypes.c_void_p)
    lib.b3SubmitClientCommandAndWaitStatus.restype = ctypes.c_void_p
    lib.b3GetStatusType.argtypes = (ctypes.c_void_p,)
    lib.b3GetStatusType.restype = ctypes.c_int
    return lib, get_client


def _bullet_handle(backend):
    """(library, handle, status type of an actual-state reply) for this
    backend's connection, or None when it cannot be had and checked."""
    api = _bullet_api()
    if api is None:
        return None
    import pybullet as pb

    lib, get_client = api
    handle = get_client(backend._c)
    if not handle:
        return None
    # The handle must be the backend's connection: same bodies, same joints.
    if (lib.b3GetNumBodies(handle) != pb.getNumBodies(physicsClientId=backend._c)
            or lib.b3GetNumJoints(handle, backend._r) != pb.getNumJoints(backend._r, physicsClientId=backend._c)):
        return None
    status = lib.b3SubmitClientCommandAndWaitStatus(handle, lib.b3RequestActualStateCommandInit(handle, backend._r))
    if not status:
        return None
    return lib, handle, lib.b3GetStatusType(status)


# -- the compiled loop ---------------------------------------------------------

def _pid_of(drive) -> Pid | None:
    if type(drive) is TorqueDrive and type(getattr(drive, "_pid", None)) is Pid:
        return drive._pid
    if type(drive) is Pid:
        return drive
    return None


class IdealLoop:
    """Steps a Twin whose two drives are ideal (tracking PIDs), many steps per
    call, in C; bit-identical to grabtwin.twin.core.run_steps."""

    @staticmethod
    def available(twin: Twin, slew=None, luff=None) -> bool:
        """Compiler and engine support here, and (if given) both drives
        ideal; False: the caller keeps its Python loop."""
        if slew is not None and _pid_of(slew) is None:
            return False
        if luff is not None and _pid_of(luff) is None:
            return False
        if compiled_library() is None or len(twin.backend.layout.scalar) > 16 or len(twin.backend.layout.spherical) > 64:
            return False
        name = twin.backend.name
        if name == "mujoco":
            return True
        if name == "pybullet":
            return _bullet_handle(twin.backend) is not None
        return False

    def __init__(self, twin: Twin, slew, luff):
        slew_pid, luff_pid = _pid_of(slew), _pid_of(luff)
        if slew_pid is None or luff_pid is None:
            raise ValueError("IdealLoop steps ideal drives only (TorqueDrive or Pid)")
        lib = compiled_library()
        if lib is None:
            raise RuntimeError("the compiled loop could not be built here (no gcc?); use the Python loop")
        self.twin, self.slew_pid, self.luff_pid = twin, slew_pid, luff_pid
        self._lib = lib
        self._keep = ()
        b = twin.backend
        m = twin.model
        self._d = np.zeros(_D_COUNT)
        self._d[_D_FRICTION], self._d[_D_DAMPING] = m.slew_friction_nm, m.slew_damping_nm_s
        self._d[_D_SMOOTHING] = forces.FRICTION_SMOOTHING_RAD_S
        self._d[_D_L0], self._d[_D_K0] = m.cable_length_m, m.axial_stiffness_n_m
        if twin.i_lateral >= 0:
            self._d[_D_K_LAT], self._d[_D_C_LAT] = m.boom_lateral_stiffness_nm_rad, m.boom_lateral_damping_nm_s
        if m.slew_friction_stiffness_nm_rad is not None:
            self._d[_D_SIGMA] = m.slew_friction_stiffness_nm_rad
        self._coef = np.ascontiguousarray(twin._bend_coef, dtype=float).reshape(-1).copy()
        if len(self._coef) == 0:
            self._coef = np.zeros(1)
        bending = int(twin._bending)
        head = [twin.i_slew, twin.i_luff, twin.i_stretch, twin.i_lateral]
        if b.name == "mujoco":
            import mujoco

            grab = mujoco.mj_name2id(b.model, mujoco.mjtObj.mjOBJ_BODY, GRAB_LINK)
            if grab < 0:
                raise KeyError(f"{b.urdf_path}: no link {GRAB_LINK!r}")
            ns, nb = len(b.layout.scalar), len(b.layout.spherical)
            self._ints = np.array([ns, nb, bending, *head, grab, *b._sq, *b._sv, *b._bv], dtype=np.intc)
            d = b.data
            self._keep = (d.qpos, d.qvel, d.qfrc_applied, d.xipos)
            self._arrays = np.array([a.ctypes.data for a in self._keep], dtype=np.uintp)
            mjlib = ctypes.CDLL(_mujoco_library())
            self._mj_step = ctypes.cast(mjlib.mj_step, ctypes.c_void_p).value
            self._mj_kinematics = ctypes.cast(mjlib.mj_kinematics, ctypes.c_void_p).value
            self._m, self._data = b.model._address, d._address
            self._run = self._run_mujoco
        elif b.name == "pybullet":
            import pybullet as pb

            found = _bullet_handle(b)
            if found is None:
                raise RuntimeError("pybullet's client handle cannot be reached here; use the Python loop")
            blib, self._sm, state_ok = found
            u = [pb.getJointInfo(b._r, j, physicsClientId=b._c)[4] for j in b._si]
            bu = [pb.getJointInfo(b._r, j, physicsClientId=b._c)[4] for j in b._bi]
            self._ints = np.array([b._r, len(b._si), len(b._bi), bending, *head, b._links[GRAB_LINK], state_ok,
                                   *b._si, *u, *b._bi, *bu], dtype=np.intc)
            self._fns = np.array([ctypes.cast(getattr(blib, f), ctypes.c_void_p).value for f in _BULLET_FUNCTIONS],
                                 dtype=np.uintp)
            self._run = self._run_bullet
        else:
            raise ValueError(f"no compiled loop for backend {b.name!r}")

    def _run_bullet(self, refs, counts, out, n):
        return self._lib.grabtwin_bullet_run(self._fns.ctypes.data, self._sm, self._ints.ctypes.data,
                                             self._d.ctypes.data, self._coef.ctypes.data, refs.ctypes.data,
                                             counts.ctypes.data, out.ctypes.data, n)

    def _run_mujoco(self, refs, counts, out, n):
        return self._lib.grabtwin_mujoco_run(self._mj_step, self._mj_kinematics, self._m, self._data, self._arrays.ctypes.data,
                                             self._ints.ctypes.data, self._d.ctypes.data, self._coef.ctypes.data,
                                             refs.ctypes.data, counts.ctypes.data, out.ctypes.data, n)

    def run(self, refs: np.ndarray, counts: np.ndarray, out: np.ndarray) -> None:
        """refs: (n_steps, 5) float64 per step: slew_ref, slew_rate_ref,
        luff_ref, luff_rate_ref, paid-out cable length (NaN, or the length
        last applied: leave the rope as it is). counts: (n_steps,) rows to
        record at each step (bools or ints). For each step i, from the state
        at its start: the two PIDs' efforts; ``counts[i]`` rows of ``out``
        (the next free ones) = [q_s, qd_s, q_l, qd_l, q_stretch, tau_s,
        tau_l, grab_x, grab_y, grab_z] (grab: centre of mass of the grab link
        at that state); a changed paid-out length applied
        (``Twin.set_paid_out_length``); ``Twin.step``. The Pid objects'
        integrals and the twin's rope and slew ring state are written back, so that the
        caller may switch to the Python loop at any call boundary."""
        refs = np.ascontiguousarray(refs, dtype=np.float64)
        n = len(refs)
        if refs.shape != (n, 5):
            raise ValueError(f"refs must be (n_steps, 5), not {refs.shape}")
        counts = np.ascontiguousarray(counts, dtype=np.int64)
        if counts.shape != (n,) or (n and counts.min() < 0):
            raise ValueError("counts must be (n_steps,) non-negative")
        rows = int(counts.sum())
        if not (out.flags.c_contiguous and out.dtype == np.float64 and out.ndim == 2 and out.shape[1] == OUT_WIDTH
                and out.shape[0] >= rows):
            raise ValueError(f"out must be C-contiguous float64 (>= {rows}, {OUT_WIDTH})")
        if n == 0:
            return
        twin, d = self.twin, self._d
        for base, pid in ((_D_KP_S, self.slew_pid), (_D_KP_L, self.luff_pid)):
            d[base:base + 6] = (pid.kp, pid.ki, pid.kd, pid.dt, pid.integral, pid.gravity)
        d[_D_REST], d[_D_STIFFNESS], d[_D_CABLE] = twin.stretch_rest_m, twin.stiffness_n_m, twin.paid_out_m
        d[_D_RING], d[_D_RING_Q] = twin.ring_friction_nm, twin.ring_angle_rad
        done = self._run(refs, counts, out, n)
        twin.ring_friction_nm, twin.ring_angle_rad = float(d[_D_RING]), float(d[_D_RING_Q])
        self.slew_pid.integral, self.luff_pid.integral = float(d[_D_INT_S]), float(d[_D_INT_L])
        twin.stretch_rest_m, twin.stiffness_n_m = float(d[_D_REST]), float(d[_D_STIFFNESS])
        twin.paid_out_m = float(d[_D_CABLE])
        twin.backend.kinematics_stale()
        if done != n:
            raise RuntimeError(f"{twin.backend.name}: the engine refused a command at step {-done - 1} of {n}")


def _mujoco_library() -> str:
    import mujoco

    directory = Path(mujoco.__file__).resolve().parent
    libs = sorted(directory.glob("libmujoco.so*"))
    if not libs:
        raise OSError(f"no libmujoco.so in {directory}")
    return str(libs[0])
