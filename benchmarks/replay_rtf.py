"""Real-time factor of a log replay, per backend, rope segment count and
hydraulics mode (none: ideal drives; slew: slew FMU; full: slew and luff FMUs).

RTF = wall time / simulated time of the fixed-step loop (model build and
URDF load excluded; they happen once per replay, ~50 ms). Median of
--repeats runs, all configurations interleaved in the same run so that
machine load affects them alike.

    python benchmarks/replay_rtf.py [--repeats 5] [--log NAME] [--segments default 2 4 8]
                                    [--hydraulics none slew full] [--timestep-ms 2]

The timestep is also the FMUs' communication step.

    python benchmarks/replay_rtf.py --hold-log [--repeats 5] [--long-s 600] [--short-s 10]

measures the core's own cost against the bare engine: a synthetic hold log
(machine standing still, 100 Hz samples) of --long-s and --short-s seconds,
each timed as a whole-process run would be (twin built, URDF loaded, placed,
stepped, closed); the difference per simulated second of (long - short)
cancels everything paid once. Bare engine: the very URDF the twin generated,
loaded by the backend with the same settings (motors off, contacts off, 2 ms)
and stepped with nothing else per step: PyBullet ``stepSimulation`` in a
Python loop, MuJoCo ``mj_step(nstep=n)`` with the holding efforts set once in
``qfrc_applied`` (the state stays where the twin holds it, so that no joint
limit becomes active). Twin: ``replay`` of the hold log with ideal drives,
as ``grabtwin simulate`` runs it (references, the stepping core, the
simulated log), in the compiled loop (grabtwin.twin.kernel) and with the loop
kept in Python. All configurations interleaved, median of --repeats.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log
from grabtwin.model.parameters import ModelOptions
from grabtwin.twin.replay import ReplayOptions, replay

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--log", default="sample-01-slew90-L05")
    ap.add_argument("--segments", nargs="+", default=["default", "2", "4", "8"],
                    help="segment counts; 'default' is the model's own choice (1 at 5 m)")
    ap.add_argument("--hydraulics", nargs="+", default=["none"], choices=["none", "slew", "full"])
    ap.add_argument("--timestep-ms", type=float, default=2.0, help="physics and FMU communication step")
    ap.add_argument("--hold-log", action="store_true", help="bare engine vs twin on a synthetic hold log")
    ap.add_argument("--long-s", type=float, default=600.0)
    ap.add_argument("--short-s", type=float, default=10.0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as onboard
    if args.hold_log:
        hold_log(args)
        return
    ds = load_datasheet(SAMPLES / f"{args.log}.toml")
    log = read_log(SAMPLES / f"{args.log}.csv")
    counts = [None if n == "default" else int(n) for n in args.segments]
    configs = [(b, n, h) for b in ("pybullet", "mujoco") for n in counts for h in args.hydraulics]
    rtf = {c: [] for c in configs}
    for _ in range(args.repeats):
        for backend, n, h in configs:
            r = replay(ds, log, ReplayOptions(backend=backend, model=ModelOptions(segments=n), hydraulics=h,
                                              timestep_s=args.timestep_ms * 1e-3))
            rtf[(backend, n, h)].append(r.real_time_factor)
    print(f"log {args.log} ({log.time[-1] - log.time[0]:.0f} s), dt {args.timestep_ms:g} ms, one core, "
          f"median of {args.repeats}")
    print("| backend | segments | hydraulics | RTF median | min | max | vs none |")
    print("|---|---|---|---|---|---|---|")
    for (backend, n, h), values in rtf.items():
        label = "default" if n is None else str(n)
        base = statistics.median(rtf[(backend, n, "none")]) if (backend, n, "none") in rtf else float("nan")
        med = statistics.median(values)
        print(f"| {backend} | {label} | {h} | {med:.4f} | {min(values):.4f} | {max(values):.4f} | {med / base:.2f}x |")


def _hold_run(ds, backend: str, mode: str, duration_s: float, dt: float) -> float:
    """Wall time of one whole hold run: build, load, place, step, close."""
    import numpy as np

    from grabtwin.model.parameters import static_luff_torque_nm
    from grabtwin.twin import forces
    from grabtwin.twin.machine import Twin

    slew0, luff0, length = 0.0, 0.6, 5.0
    n = int(round(duration_s / dt))
    start = time.perf_counter()
    twin = Twin(ds, length, backend=backend, timestep_s=dt)
    try:
        twin.place(slew0, luff0)
        m = twin.model
        static_luff = static_luff_torque_nm(m, luff0)
        if mode == "bare-hold":  # PyBullet: the holding efforts re-applied before each step
            import pybullet as pb

            b = twin.backend
            state = twin.read()
            e = [0.0] * len(b.layout.scalar)
            e[twin.i_luff] = static_luff
            e[twin.i_stretch] = forces.rope_axial_force_n(state.q[twin.i_stretch], 0.0, twin.stiffness_n_m)
            step, control, c, r, si, torque = pb.stepSimulation, pb.setJointMotorControlArray, b._c, b._r, b._si, \
                pb.TORQUE_CONTROL
            for _ in range(n):
                control(r, si, torque, forces=e, physicsClientId=c)
                step(physicsClientId=c)
        elif mode == "bare":
            b = twin.backend
            if backend == "pybullet":
                import pybullet as pb

                step, c = pb.stepSimulation, b._c
                for _ in range(n):
                    step(physicsClientId=c)
            else:
                import mujoco

                state = twin.read()
                e = np.zeros(len(b.layout.scalar))
                e[twin.i_luff] = static_luff
                e[twin.i_stretch] = forces.rope_axial_force_n(state.q[twin.i_stretch], 0.0, twin.stiffness_n_m)
                b.apply(e)
                mujoco.mj_step(b.model, b.data, nstep=n)
        else:
            twin.close()  # the replay builds its own, as a whole run does
            _hold_replay(ds, backend, mode, duration_s, dt, (slew0, luff0, length))
            return time.perf_counter() - start
        if not mode.startswith("bare"):  # the bare engines are not held by any law
            twin.backend.check()
    finally:
        twin.close()
    return time.perf_counter() - start


def _hold_replay(ds, backend: str, mode: str, duration_s: float, dt: float, pose) -> None:
    """The twin as a user runs it: ``replay`` of a hold log (machine still,
    100 Hz), through the stepping core; ``python`` keeps its loop in Python."""
    from unittest import mock

    import numpy as np

    from grabtwin.io.machine_log import MachineLog
    from grabtwin.twin import core
    from grabtwin.twin.replay import ReplayOptions, replay

    slew0, luff0, length = pose
    t = np.arange(int(round(duration_s / 0.01)) + 1) * 0.01
    columns = {"time": t, "slew_angle": np.full_like(t, slew0), "luff_angle": np.full_like(t, luff0),
               "cable_length": np.full_like(t, length)}
    log = MachineLog(source=f"hold-{duration_s:g}s", comments=(), columns=columns, units={}, dropouts={})
    options = ReplayOptions(backend=backend, timestep_s=dt)
    if mode == "python":
        with mock.patch.object(core, "_compiled_loop", lambda *a: None):
            replay(ds, log, options)
    else:
        replay(ds, log, options)


def hold_log(args) -> None:
    from grabtwin.twin.kernel import compiled_library

    ds = load_datasheet(SAMPLES / "sample-01-slew90-L05.toml")
    dt = args.timestep_ms * 1e-3
    modes = ["bare", "twin", "python"] if compiled_library() is not None else ["bare", "python"]
    configs = [(b, mode) for b in ("pybullet", "mujoco") for mode in modes]
    configs.insert(1, ("pybullet", "bare-hold"))
    per_s = {c: [] for c in configs}
    ratios = {c: [] for c in configs}
    for backend, mode in configs:  # warm-up: the first run of an engine in a process pays its set-up
        _hold_run(ds, backend, mode, 1.0, dt)
    for _ in range(args.repeats):
        this = {}
        for backend, mode in configs:
            long = _hold_run(ds, backend, mode, args.long_s, dt)
            short = _hold_run(ds, backend, mode, args.short_s, dt)
            this[(backend, mode)] = (long - short) / (args.long_s - args.short_s)
            per_s[(backend, mode)].append(this[(backend, mode)])
        for backend, mode in configs:
            ratios[(backend, mode)].append(this[(backend, mode)] / this[(backend, "bare")])
    print(f"hold log {args.long_s:g} s - {args.short_s:g} s, 100 Hz samples, dt {args.timestep_ms:g} ms, "
          f"one core, median of {args.repeats} (ratio: per repeat, same run)")
    print("| backend | loop | wall per simulated s [ms] | per step [us] | vs bare (median) | min | max |")
    print("|---|---|---|---|---|---|---|")
    for (backend, mode), values in per_s.items():
        med = statistics.median(values)
        r = ratios[(backend, mode)]
        label = {"bare": "bare engine", "bare-hold": "bare engine + holding efforts applied per step",
                 "twin": "twin, compiled loop", "python": "twin, Python loop"}[mode]
        print(f"| {backend} | {label} | {med * 1e3:.2f} | {med * dt * 1e6:.2f} | {statistics.median(r):.2f}x "
              f"| {min(r):.2f}x | {max(r):.2f}x |")


if __name__ == "__main__":
    main()
