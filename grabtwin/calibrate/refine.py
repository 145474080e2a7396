"""Gradient-free, bounded refinement of the best design points.

Two interchangeable refiners, chosen by ``RefineSettings.refiner``
(``grabtwin calibrate --refiner``, ``grabtwin.calibrate(refiner=...)``):

* ``scipy`` (the default): scipy.optimize.minimize(method="Nelder-Mead",
  bounds=[(0, 1)] * d), which clips trial points to the box, with Gao & Han's
  adaptive coefficients (they keep the simplex from collapsing for d >= 5
  factors).
* ``optimistix``: optimistix.NelderMead over a ``jax.pure_callback``
  objective, float64; grabtwin/calibrate/refine_optimistix.py says how the
  bounds, the tolerances and the budget are carried over.

Both run one Nelder-Mead per start point on the cost 1 - FID in normalised
factor coordinates u in [0, 1]^d, from an initial simplex of a step of
``initial_step`` along each axis (scipy: inwards at the upper bound;
optimistix: at most that, towards the middle of the band), stop on the same
criteria (every vertex within ``xatol`` of the best in every coordinate and
every cost within ``fatol`` of the best one) or when the evaluation budget
is spent, and go through the same evaluation path below: a cache of the
points already evaluated, the exact budget count, and the coordinating
thread that hands the points to ``batch_cost`` (where the calibration reads
the run store and runs the executor), so both resume from the run store
alike. BENCHMARKS.md ("Refinement: scipy and optimistix") compares them on
the main job.

Why Nelder-Mead: the simulated FID is not smooth in the parameters (discrete
time steps, Coulomb friction, relief valves), which a derivative-free simplex
method tolerates; a gradient method would need finite differences (d + 1
simulations per gradient). Powell (also bounded in scipy) does line searches
of many evaluations along one direction; Nelder-Mead takes one or two
evaluations per step and makes progress within small budgets.

Budget: in evaluations, counted here (distinct new points; a repeated point
is answered from the cache, the start point is known from the design), and
enforced exactly: the optimiser is stopped when a point beyond the budget is
asked for, whatever its own iteration count.

Several starts run side by side (threads, one per start, each blocking on
its evaluations) so that a parallel executor evaluates one point per start
at a time (or a start's whole batch, when the optimistix refiner asks for a
simplex at once).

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

__all__ = ["DEFAULT_REFINER", "REFINERS", "RefineSettings", "StartOutcome", "refine", "split_budget"]

REFINERS = ("scipy", "optimistix")
# The default is the better of the two on the main job (BENCHMARKS.md,
# "Refinement: scipy and optimistix").
DEFAULT_REFINER = "scipy"


@dataclass(frozen=True)
class RefineSettings:
    """Nelder-Mead settings, in normalised coordinates (u in [0, 1]) and cost units (1 - FID)."""

    initial_step: float = 0.1  # simplex edge: a tenth of each factor's range around the start
    xatol: float = 1e-3  # converged when the simplex is within 0.1 % of every range ...
    fatol: float = 1e-6  # ... and its costs agree to 1e-6 in FID
    adaptive: bool = True  # Gao & Han's coefficients (scipy only: optimistix has the standard ones)
    refiner: str = DEFAULT_REFINER  # one of REFINERS

    def __post_init__(self) -> None:
        if not 0.0 < self.initial_step <= 0.5:
            raise ValueError(f"initial_step must be in (0, 0.5], got {self.initial_step!r}")
        if self.xatol <= 0.0 or self.fatol <= 0.0:
            raise ValueError("xatol and fatol must be > 0")
        if self.refiner not in REFINERS:
            raise ValueError(f"refiner must be one of {', '.join(REFINERS)} (got {self.refiner!r})")


@dataclass(frozen=True)
class StartOutcome:
    x0: tuple[float, ...]
    cost0: float
    best_x: tuple[float, ...]
    best_cost: float
    evaluations: int  # distinct points evaluated for this start, the start point not counted
    stop_reason: str  # 'converged' | 'budget' | the optimiser's message ('max_steps' for optimistix's step cap)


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


def initial_steps(x0: np.ndarray, step: float) -> np.ndarray:
    """Signed step along each axis of the initial simplex: inwards from a start on (or near) the upper bound."""
    return np.where(x0 + step <= 1.0, step, -step)


class _StartRunner(threading.Thread):
    """One Nelder-Mead run; every evaluation is a round trip through the coordinating thread."""

    def __init__(self, x0: np.ndarray, cost0: float, budget: int, settings: RefineSettings,
                 minimiser: Callable[[Callable[[list[np.ndarray]], list[float]], np.ndarray], str]) -> None:
        super().__init__(daemon=True)  # never keeps a killed calibration alive
        self.x0 = np.clip(np.asarray(x0, dtype=float), 0.0, 1.0)
        self.cost0 = float(cost0)
        self.budget = budget
        self.settings = settings
        self.minimiser = minimiser  # (costs, x0) -> stop reason; raises what costs raises
        self.outbox: queue.Queue = queue.Queue()  # ('eval', [x, ...]) | ('done', StartOutcome) | ('error', exc)
        self.inbox: queue.Queue = queue.Queue()  # [cost, ...] | _STOP
        self._seen: dict[bytes, float] = {self.x0.tobytes(): self.cost0}
        self._used = 0
        self._best = (self.cost0, self.x0.copy())

    def costs(self, points: Sequence[np.ndarray]) -> list[float]:
        """Costs of a batch of points (one for scipy; a simplex at a time may come from optimistix).

        New points are evaluated in one round trip, in the given order; once
        the budget is spent the points that still fit are evaluated (and
        kept) and _BudgetSpent is raised, so the count is exact whatever the
        batch size.
        """
        xs = [np.clip(np.asarray(x, dtype=float), 0.0, 1.0) for x in points]
        new: dict[bytes, np.ndarray] = {}
        for x in xs:  # clipping/reflection to the bounds makes repeated points common
            key = x.tobytes()
            if key not in self._seen and key not in new:
                new[key] = x
        room = self.budget - self._used
        spent = len(new) > room
        todo = list(new.items())[: max(room, 0)]
        if todo:
            self._used += len(todo)
            self.outbox.put(("eval", [x.copy() for _, x in todo]))
            reply = self.inbox.get()
            if reply is _STOP:
                raise _Stopped
            for (key, x), cost in zip(todo, reply):
                cost = float(cost)
                self._seen[key] = cost
                if cost < self._best[0]:
                    self._best = (cost, x.copy())
        if spent:
            raise _BudgetSpent
        return [self._seen[x.tobytes()] for x in xs]

    def run(self) -> None:
        try:
            try:
                reason = self.minimiser(self.costs, self.x0)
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


class _ScipyNelderMead:
    """scipy's bounded Nelder-Mead; the evaluation budget is enforced by the costs callable."""

    def __init__(self, settings: RefineSettings) -> None:
        self.settings = settings

    def __call__(self, costs: Callable[[list[np.ndarray]], list[float]], x0: np.ndarray) -> str:
        # Imported here, like scipy.stats in design.py: spawned executor workers
        # import this package for the objective wrapper only.
        from scipy.optimize import minimize

        s = self.settings
        simplex = np.tile(x0, (x0.size + 1, 1))
        simplex[1:] += np.diag(initial_steps(x0, s.initial_step))
        result = minimize(
            lambda x: costs([x])[0],
            x0,
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * x0.size,
            options={
                "initial_simplex": simplex,
                "xatol": s.xatol,
                "fatol": s.fatol,
                "adaptive": s.adaptive,
                # The evaluation budget is enforced by costs(), exactly.
                "maxiter": 10**9,
                "maxfev": 10**9,
            },
        )
        return "converged" if result.success else str(result.message)


def _minimiser(settings: RefineSettings):
    if settings.refiner == "optimistix":
        # Imported only when chosen: jax costs ~2 s to import, and the default
        # path (and every executor worker) does without it.
        from grabtwin.calibrate.refine_optimistix import OptimistixNelderMead

        return OptimistixNelderMead(settings)
    return _ScipyNelderMead(settings)


def refine(
    batch_cost: Callable[[list[np.ndarray]], list[float]],
    starts: Sequence[tuple[Sequence[float], float]],
    budgets: Sequence[int],
    settings: RefineSettings | None = None,
) -> list[StartOutcome]:
    """Minimise a cost over [0, 1]^d from several starts; returns one outcome per start.

    ``starts``: (u0, cost at u0) pairs, the cost already known (a design
    point), so it is not evaluated again. ``budgets``: new evaluations per
    start. ``batch_cost`` receives each round's points (those of every
    running start, in start order: one per start for scipy, up to d + 1 for
    optimistix's simplex evaluations) and returns their costs in that order;
    it is where the caller evaluates in parallel, caches and records.
    """
    settings = settings if settings is not None else RefineSettings()
    if len(starts) != len(budgets):
        raise ValueError(f"{len(starts)} starts but {len(budgets)} budgets")
    if not starts:
        return []
    # One minimiser for all starts: optimistix compiles its solver once per
    # refine() call and shares it between the starts' threads.
    minimiser = _minimiser(settings)
    runners = [_StartRunner(np.asarray(u0, dtype=float), c0, b, settings, minimiser)
               for (u0, c0), b in zip(starts, budgets)]
    outcomes: list[StartOutcome | None] = [None] * len(runners)
    for r in runners:
        r.start()
    try:
        active = list(enumerate(runners))
        while active:
            requests: list[tuple[_StartRunner, list[np.ndarray]]] = []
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
                points = [x for _, xs in requests for x in xs]
                costs = list(batch_cost(points))
                if len(costs) != len(points):
                    raise RuntimeError(f"batch_cost returned {len(costs)} costs for {len(points)} points")
                k = 0
                for runner, xs in requests:
                    runner.inbox.put(costs[k : k + len(xs)])
                    k += len(xs)
    finally:
        for runner in runners:
            if runner.is_alive():
                runner.inbox.put(_STOP)
        for runner in runners:
            runner.join(timeout=5.0)
    return [o for o in outcomes if o is not None]
