"""Gradient-free, bounded refinement of the best design points.

Method: scipy.optimize.minimize(method="Nelder-Mead", bounds=[(0, 1)] * d),
one run per start point, on the cost 1 - FID in normalised factor
coordinates u in [0, 1]^d.

Why Nelder-Mead from scipy, and not optimistix:

* The objective is an external simulation (a co-simulation of MuJoCo/PyBullet
  mechanics and FMU hydraulics), not JAX-traceable. Through
  ``jax.pure_callback`` it would be declared pure, and XLA may then drop or
  repeat calls: unacceptable for an evaluation that costs seconds and writes
  to the run store. ``io_callback`` avoids that but leaves the rest.
* optimistix's minimisers (its NelderMead included) take no bounds; the
  factor bounds would need a transform (sigmoid), which distorts the simplex
  near the bounds, where a calibration optimum often lies. scipy's bounded
  Nelder-Mead clips trial points to the box.
* The budget is in evaluations. optimistix counts solver steps inside a
  jitted while loop; here the objective wrapper counts evaluations and stops
  the optimiser exactly when the budget is spent.
* Several starts run side by side (threads, one per start, each blocking on
  its evaluations) so that a parallel executor evaluates one point per start
  at a time; optimistix's single jitted loop cannot interleave that way.
* The simulated FID is not smooth in the parameters (discrete time steps,
  Coulomb friction, relief valves), which a derivative-free simplex method
  tolerates; a gradient method would need finite differences (d+1
  simulations per gradient) anyway.
Powell (also bounded in scipy) does line searches of many evaluations along
one direction; Nelder-Mead takes one or two evaluations per step and makes
progress within small budgets. Gao & Han's adaptive coefficients are used by
default, since they keep the simplex from collapsing for d >= 5 factors.

Determinism (needed for resume): each start's trajectory depends only on the
costs it is given; the starts are advanced in lockstep rounds and each round's
requests are handed to ``batch_cost`` in start order. Rerunning with the
same costs (from the run store's cache) replays the same points.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["RefineSettings", "StartOutcome", "refine", "split_budget"]


@dataclass(frozen=True)
class RefineSettings:
    """Nelder-Mead settings, in normalised coordinates (u in [0, 1]) and cost units (1 - FID)."""

    initial_step: float = 0.1  # simplex edge: a tenth of each factor's range around the start
    xatol: float = 1e-3  # converged when the simplex is within 0.1 % of every range ...
    fatol: float = 1e-6  # ... and its costs agree to 1e-6 in FID
    adaptive: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.initial_step <= 0.5:
            raise ValueError(f"initial_step must be in (0, 0.5], got {self.initial_step!r}")
        if self.xatol <= 0.0 or self.fatol <= 0.0:
            raise ValueError("xatol and fatol must be > 0")


@dataclass(frozen=True)
class StartOutcome:
    x0: tuple[float, ...]
    cost0: float
    best_x: tuple[float, ...]
    best_cost: float
    evaluations: int  # distinct points evaluated for this start, the start point not counted
    stop_reason: str  # 'converged' | 'budget' | scipy's message


def split_budget(evaluations: int, starts: int) -> list[int]:
    """Evaluations per start: as even as possible, the earlier (better) starts get the remainder."""
    if starts < 1:
        return []
    base, extra = divmod(max(0, int(evaluations)), starts)
    return [base + (1 if i < extra else 0) for i in range(starts)]


class _BudgetSpent(Exception):
    pass


class _Stopped(Exception):
    pass


_STOP = object()


class _StartRunner(threading.Thread):
    """One Nelder-Mead run; every evaluation is a round trip through the coordinating thread."""

    def __init__(self, x0: np.ndarray, cost0: float, budget: int, settings: RefineSettings) -> None:
        super().__init__(daemon=True)  # never keeps a killed calibration alive
        self.x0 = np.clip(np.asarray(x0, dtype=float), 0.0, 1.0)
        self.cost0 = float(cost0)
        self.budget = budget
        self.settings = settings
        self.outbox: queue.Queue = queue.Queue()  # ('eval', x) | ('done', StartOutcome) | ('error', exc)
        self.inbox: queue.Queue = queue.Queue()  # cost | _STOP
        self._seen: dict[bytes, float] = {self.x0.tobytes(): self.cost0}
        self._used = 0
        self._best = (self.cost0, self.x0.copy())

    def _initial_simplex(self) -> np.ndarray:
        d = self.x0.size
        simplex = np.tile(self.x0, (d + 1, 1))
        step = self.settings.initial_step
        for i in range(d):
            # Step inwards from a start on (or near) the upper bound.
            simplex[i + 1, i] += step if self.x0[i] + step <= 1.0 else -step
        return simplex

    def _cost(self, x: np.ndarray) -> float:
        x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        key = x.tobytes()
        if key in self._seen:  # clipping to the bounds makes repeated points common
            return self._seen[key]
        if self._used >= self.budget:
            raise _BudgetSpent
        self._used += 1
        self.outbox.put(("eval", x.copy()))
        reply = self.inbox.get()
        if reply is _STOP:
            raise _Stopped
        cost = float(reply)
        self._seen[key] = cost
        if cost < self._best[0]:
            self._best = (cost, x.copy())
        return cost

    def run(self) -> None:
        # Imported here, like scipy.stats in design.py: spawned executor workers
        # import this package for the objective wrapper only.
        from scipy.optimize import minimize

        s = self.settings
        try:
            try:
                result = minimize(
                    self._cost,
                    self.x0,
                    method="Nelder-Mead",
                    bounds=[(0.0, 1.0)] * self.x0.size,
                    options={
                        "initial_simplex": self._initial_simplex(),
                        "xatol": s.xatol,
                        "fatol": s.fatol,
                        "adaptive": s.adaptive,
                        # The evaluation budget is enforced by _cost, exactly.
                        "maxiter": 10**9,
                        "maxfev": 10**9,
                    },
                )
                reason = "converged" if result.success else str(result.message)
            except _BudgetSpent:
                reason = "budget"
            best_cost, best_x = self._best
            self.outbox.put(
                (
                    "done",
                    StartOutcome(
                        x0=tuple(self.x0.tolist()),
                        cost0=self.cost0,
                        best_x=tuple(best_x.tolist()),
                        best_cost=best_cost,
                        evaluations=self._used,
                        stop_reason=reason,
                    ),
                )
            )
        except _Stopped:
            return
        except BaseException as exc:  # reported to the coordinating thread, re-raised there
            self.outbox.put(("error", exc))


def refine(
    batch_cost: Callable[[list[np.ndarray]], list[float]],
    starts: Sequence[tuple[Sequence[float], float]],
    budgets: Sequence[int],
    settings: RefineSettings | None = None,
) -> list[StartOutcome]:
    """Minimise a cost over [0, 1]^d from several starts; returns one outcome per start.

    ``starts``: (u0, cost at u0) pairs, the cost already known (a design
    point), so it is not evaluated again. ``budgets``: new evaluations per
    start. ``batch_cost`` receives each round's points (at most one per
    running start, in start order) and returns their costs in that order; it
    is where the caller evaluates in parallel, caches and records.
    """
    settings = settings if settings is not None else RefineSettings()
    if len(starts) != len(budgets):
        raise ValueError(f"{len(starts)} starts but {len(budgets)} budgets")
    runners = [_StartRunner(np.asarray(u0, dtype=float), c0, b, settings) for (u0, c0), b in zip(starts, budgets)]
    outcomes: list[StartOutcome | None] = [None] * len(runners)
    for r in runners:
        r.start()
    try:
        active = list(enumerate(runners))
        while active:
            requests: list[tuple[_StartRunner, np.ndarray]] = []
            still_running = []
            for i, runner in active:  # start order: keeps every round deterministic
                kind, payload = runner.outbox.get()
                if kind == "eval":
                    requests.append((runner, payload))
                    still_running.append((i, runner))
                elif kind == "done":
                    outcomes[i] = payload
                else:
                    raise payload
            active = still_running
            if requests:
                costs = list(batch_cost([x for _, x in requests]))
                if len(costs) != len(requests):
                    raise RuntimeError(f"batch_cost returned {len(costs)} costs for {len(requests)} points")
                for (runner, _), cost in zip(requests, costs):
                    runner.inbox.put(cost)
    finally:
        for runner in runners:
            if runner.is_alive():
                runner.inbox.put(_STOP)
        for runner in runners:
            runner.join(timeout=5.0)
    return [o for o in outcomes if o is not None]
