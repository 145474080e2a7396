"""The one stepping core: the loop every simulation of the twin runs through.

The log replay, the validation rig and the live runtime all advance the twin
here, with the same order of operations at every physics step i (state at
t_i = t0 + i dt):

1. each drive (an ``Actuator``) turns the state at t_i and the references at
   t_i into its effort for [t_i, t_i + dt];
2. every sample whose time is nearest to t_i is recorded (the state at t_i
   and those efforts);
3. the winch's paid-out length at t_i is applied, the twin takes the step with
   the passive laws added (``Twin.step``);
4. each drive is told the state at t_i + dt (``finish``: an FMU advances over
   the step with it, staggered coupling, see grabtwin.twin.drives).

``SteppingCore.advance(sample_times)`` runs this up to the nearest step of the
last sample time and through that step, so afterwards the twin has simulated
up to ``core.time`` (at most dt/2 past the last sample). It asks its
``Reference`` for the references of exactly the steps it takes, and only
then: a live reference is fed the samples as they arrive and never looks
ahead. The rows recorded come back as ``Frames`` and go to every observer
(the recorder, the live publisher, a viewer), once per ``advance``.

Ideal drives on a backend that supports it run the same loop in C
(grabtwin.twin.kernel), bit-identical to this one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from grabtwin.twin.machine import Twin

# The columns every recorded row has, in the machine-log names where the
# machine log has one (grabtwin/io/units.py); ``rope_stretch`` is the stretch
# joint's coordinate, which only the validation rig reads.
STATE_COLUMNS = (
    "slew_angle", "slew_rate", "luff_angle", "luff_rate", "rope_stretch",
    "slew_torque", "luff_torque", "grab_x", "grab_y", "grab_z",
)
# References per step: what the drives follow and what the winch has paid out.
REF_SLEW, REF_SLEW_RATE, REF_LUFF, REF_LUFF_RATE, REF_CABLE = range(5)
REFERENCE_WIDTH = 5


@runtime_checkable
class Actuator(Protocol):
    """A drive of one joint, as the core steps it.

    ``__call__`` gives the effort [N.m] for the step [t, t + dt] from the
    joint's state at t and its reference; ``finish`` receives the state at
    t + dt once the mechanics have taken the step. ``valve`` is the valve
    command of the last call (NaN for a drive without a valve), ``pressures``
    its chamber pressures at the time of the last call's state (empty for a
    drive without hydraulics)."""

    hydraulic: bool
    valve: float

    @property
    def pressures(self) -> dict[str, float]: ...

    def __call__(self, t: float, q: float, qd: float, q_ref: float, qd_ref: float) -> float: ...

    def finish(self, t: float, q: float, qd: float) -> None: ...

    def close(self) -> None: ...


class Reference(Protocol):
    """The references of the steps the core takes."""

    def start(self) -> tuple[float, float, float, float]:
        """Slew angle and rate, luff angle and rate at step 0: where the
        twin is placed."""
        ...

    def steps(self, i0: int, i1: int) -> np.ndarray:
        """(i1 - i0, REFERENCE_WIDTH) float64 for steps i0 .. i1-1: slew angle,
        slew rate, luff angle, luff rate [SI] and the paid-out cable length
        [m]. Called once per step, in increasing order."""
        ...


@dataclass(frozen=True)
class Frames:
    """Rows recorded by one ``advance``: one per sample time."""

    time: np.ndarray  # the sample times asked for
    step_time: np.ndarray  # t_i of the step each row was taken at
    columns: dict[str, np.ndarray]  # STATE_COLUMNS, cable_length, valves, pressures

    def __len__(self) -> int:
        return len(self.time)


Observer = Callable[[Frames], None]


class SteppingCore:
    """A twin, its two drives and their references, stepped as one."""

    def __init__(self, twin: Twin, slew: Actuator, luff: Actuator, reference: Reference, *, t0: float = 0.0,
                 observers: Sequence[Observer] = (), compiled: bool = True):
        """``compiled=False`` keeps the loop in Python even where the C loop
        could take it (the tests compare the two)."""
        self.twin = twin
        self.slew, self.luff = slew, luff
        self.reference = reference
        self.t0 = float(t0)
        self.dt = twin.timestep_s
        self.observers: list[Observer] = list(observers)
        self.i = 0  # the next step to take; the twin's state is at t0 + i dt
        self._pressure_names = tuple(slew.pressures) + tuple(luff.pressures)
        self._kernel = _compiled_loop(twin, slew, luff) if compiled else None

    @property
    def time(self) -> float:
        """Machine time up to which the twin has simulated."""
        return self.t0 + self.i * self.dt

    def advance(self, sample_times: Sequence[float] | np.ndarray) -> Frames:
        """Record one row at each sample time (increasing) and simulate up to
        the last one. A sample whose nearest step has already been taken is
        recorded at the present step."""
        times = np.asarray(sample_times, dtype=float)
        targets = np.maximum(np.rint((times - self.t0) / self.dt).astype(np.int64), self.i) if len(times) else \
            np.zeros(0, np.int64)
        i0 = self.i
        i1 = int(targets[-1]) + 1 if len(times) else i0
        refs = np.ascontiguousarray(self.reference.steps(i0, i1), dtype=float)
        counts = np.bincount(targets - i0, minlength=i1 - i0).astype(np.int64)
        rows = np.empty((len(times), len(STATE_COLUMNS)))
        extra = np.empty((len(times), 2 + len(self._pressure_names)))
        if self._kernel is not None:
            self._kernel.run(refs, counts, rows)
            extra[:, 0], extra[:, 1] = self.slew.valve, self.luff.valve
            extra[:, 2:] = np.nan  # ideal drives have no pressures
        else:
            run_steps(self.twin, self.slew, self.luff, refs, counts, rows, extra, t0=self.t0, i0=i0)
        self.i = i1
        columns = {name: rows[:, k] for k, name in enumerate(STATE_COLUMNS)}
        columns["cable_length"] = refs[targets - i0, REF_CABLE]
        columns["valve_slew"], columns["valve_luff"] = extra[:, 0], extra[:, 1]
        for k, name in enumerate(self._pressure_names):
            columns[name] = extra[:, 2 + k]
        frames = Frames(times, self.t0 + targets * self.dt, columns)
        for observer in self.observers:
            observer(frames)
        return frames

    def check(self) -> None:
        """Raise SimulationDiverged if the engine has left the physics."""
        self.twin.backend.check()

    def close(self) -> None:
        """Close the drives (the twin belongs to the caller)."""
        try:
            self.slew.close()
        finally:
            self.luff.close()


def run_steps(twin: Twin, slew: Actuator, luff: Actuator, refs: np.ndarray, counts: np.ndarray, rows: np.ndarray,
              extra: np.ndarray, *, t0: float, i0: int = 0) -> None:
    """The loop in Python, for any drives (steps 1-4 of the module's
    docstring), from the twin's state now at step i0 of the grid t0 + i dt: step i0 + j follows
    ``refs[j]`` and records ``counts[j]`` rows, into ``rows`` (STATE_COLUMNS)
    and ``extra`` (the two valves, then the pressures of both drives). A
    paid-out length that is NaN, or the one last applied, leaves the rope as
    it is. grabtwin.twin.kernel runs exactly this in C for ideal drives."""
    i_s, i_l, i_x = twin.i_slew, twin.i_luff, twin.i_stretch
    step, read, dt = twin.step, twin.read, twin.timestep_s
    state = read()
    k = 0
    # Python floats: the loop indexes single values, where numpy scalars
    # cost several times more per operation.
    for j, ((sr, srr, lr, lrr, paid_out), count) in enumerate(zip(refs.tolist(), counts.tolist())):
        t = t0 + (i0 + j) * dt
        q, qd = state.q, state.qd
        tau_s = slew(t, q[i_s], qd[i_s], sr, srr)
        tau_l = luff(t, q[i_l], qd[i_l], lr, lrr)
        for _ in range(count):
            grab = twin.grab_com()
            rows[k] = (q[i_s], qd[i_s], q[i_l], qd[i_l], q[i_x], tau_s, tau_l, grab[0], grab[1], grab[2])
            extra[k, 0], extra[k, 1] = slew.valve, luff.valve
            extra[k, 2:] = [*slew.pressures.values(), *luff.pressures.values()]
            k += 1
        if paid_out == paid_out and paid_out != twin.paid_out_m:  # NaN == NaN is False
            twin.set_paid_out_length(paid_out)
        step(state, tau_s, tau_l)
        state = read()
        q, qd = state.q, state.qd
        slew.finish(t, q[i_s], qd[i_s])
        luff.finish(t, q[i_l], qd[i_l])


def _compiled_loop(twin: Twin, slew: Actuator, luff: Actuator):
    from grabtwin.twin.kernel import IdealLoop

    return IdealLoop(twin, slew, luff) if IdealLoop.available(twin, slew, luff) else None
