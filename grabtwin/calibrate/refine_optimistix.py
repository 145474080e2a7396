"""The optimistix refiner: optimistix.NelderMead over the twin through ``jax.pure_callback``.

Imported only when ``RefineSettings.refiner == "optimistix"`` (jax takes
seconds to import and the default path does without it).
grabtwin.calibrate.refine runs it per start, in a thread, with the same
``costs`` callable as scipy's refiner: the cache of evaluated points, the
exact budget and the round trips to the run store and the executor are
shared; only the simplex moves differ.

How the scipy refiner's semantics are carried over:

* Objective. The twin is numpy (MuJoCo/PyBullet, FMUs), not JAX-traceable:
  the jitted solver calls it through ``jax.pure_callback`` with a float64
  scalar result (``jax.ShapeDtypeStruct((), float64)``). "Pure" allows XLA
  to drop an unused call or to repeat one; neither costs anything here:
  every result feeds the solver's state (nothing to drop), and a repeated
  point is answered from the cache without a new evaluation. The shrink step
  evaluates the whole simplex under ``vmap``; ``vmap_method="expand_dims"``
  hands it to the callback as one batch, which the executor runs in
  parallel.
* float64. The solver runs under ``jax.enable_x64(True)``, a context manager
  whose setting is thread-local: it is entered in each start's thread for the
  solve only, so nothing else in the process (another library's JAX code)
  sees 64-bit mode switched on, and importing grabtwin changes no JAX
  setting. Without it the simplex would be float32 (7 digits), too coarse
  for the cost tolerance. The solve is pinned to the CPU
  (``jax.default_device``, same scope): a few operations per step between
  host callbacks gain nothing from an accelerator.
* Bounds. optimistix's minimisers are unbounded. The solver works in angles
  theta in R^d, and the twin is evaluated at u = (1 - cos theta) / 2, a
  smooth map of R onto [0, 1] (a bijection of [0, pi] onto it, periodic
  beyond). A constrained optimum on a bound is then a smooth minimum of
  the cost in theta (du/dtheta = 0 there), reached at a finite theta. The
  alternatives were measured (tests/test_refine_optimistix.py's quadratic
  with its optimum outside the box, 3 and 4 factors, 3 starts each):
  folding R onto [0, 1] by mirroring at the bounds leaves a kink at a bound
  optimum, on which the simplex stalled (cost gap up to 0.12); clipping in the
  callback leaves a plateau outside the box, on which it collapsed (gap up
  to 5); a sigmoid puts the bounds at infinity. The cosine map converged in
  all of them, with a gap below 1e-11. The start u0 is theta0 = arccos(1 - 2 u0),
  the solver's y = 0; a coordinate the solver has not moved (y_i == 0, as
  in every initial vertex but one coordinate) is passed as u0_i itself, bit
  for bit, so that the start is the design point already evaluated.
* Initial simplex. optimistix builds it as y0 + adelta along each axis
  (``rdelta = 0`` as y0 = 0): theta steps of 2 * initial_step, towards the
  middle of the band (the sign per axis). As |du/dtheta| <= 1/2, a vertex
  moves u by at most initial_step, exactly that at mid-band, less near a
  bound (where scipy's refiner clips its steps instead).
* Tolerances. optimistix stops when max|y_i - y_best| < atol + rtol |y_best|
  and max|f_i - f_best| < atol + rtol |f_best|, one (atol, rtol) for both.
  With rtol = 0, atol = 2 xatol and the cost scaled by 2 xatol / fatol inside
  the solver, these are the scipy refiner's two tests: every cost within
  fatol of the best one, and every vertex within 2 xatol in theta, hence
  within xatol in u in every coordinate (|du| <= |dtheta| / 2); scaling the
  cost changes no comparison the simplex makes.
* Budget. The costs callable raises once the budget is spent (or when the
  coordinating thread stops the start). An exception raised inside a
  ``pure_callback`` is outside its contract (JAX calls the behaviour
  undefined), so the callback keeps it, answers this and every later call
  with a "stop" flag (the objective's aux output) and no evaluation, and
  ``_NelderMead.terminate`` ends the solve on that flag; the kept exception
  is then re-raised here (the refiner reports 'budget'). The points
  evaluated are those that fitted the budget, as with scipy. ``max_steps``
  is only a backstop (one constant, so the solver compiles once for all
  budgets).
* Compilation. One instance serves all starts of a refinement: the jitted
  objective is a bound method of it and the start's index a traced argument,
  so optimistix compiles once per refinement (one to two seconds), not per
  start; see ``_compile`` for why that first call runs before the starts.

Two defects of optimistix 0.1.0's NelderMead are worked around here (both
found by the analytic tests):

1. A vector y0 of d >= 3 entries gets a degenerate initial simplex: its flat
   indices 1..d land in the first two vertices, d - 1 vertices equal y0, and
   the solve converges off the optimum (a 4-factor quadratic: cost 1.3
   instead of 0). Passed as d scalar leaves, each leaf's step goes to its
   own vertex, correctly. (Its ``y0_simplex`` option, the other way to give
   a simplex, refuses any simplex of d > 1.)
2. After each step its state's best and worst vertices are read from the
   simplex before the step's update, so the next reflection can start from a
   vertex no longer in the simplex, and the best point reported lags behind;
   the simplex then stalls early now and then (a 3-factor quadratic: cost
   gap 1e-2 to 0.2 with its optimum on a bound). ``_NelderMead.step``
   re-reads both from the updated simplex; the moves are optimistix's.

What still differs from scipy's: optimistix has the standard Nelder-Mead
coefficients (no Gao-Han adaptive ones: ``adaptive`` is ignored), takes the
expansion point whenever the reflection beats the best vertex, and shrinks
when a contraction fails, evaluating the whole simplex (BENCHMARKS.md,
"Refinement: scipy and optimistix", compares the two on the main job).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

# The real imports, not deferred any further: this module is imported only
# when the optimistix refiner is chosen, and a missing jax/optimistix must
# fail here, before any evaluation, with the packages named.
try:
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import jax.tree_util as jtu
    import optimistix as optx
except ImportError as exc:  # pragma: no cover - all are (transitively) declared dependencies
    raise ImportError(f"the optimistix refiner needs jax and optimistix ({exc}); pip install jax optimistix") from exc

from grabtwin.calibrate.refine import RefineSettings

__all__ = ["MAX_STEPS", "OptimistixNelderMead", "angle_map"]

# Backstop on solver steps; the evaluation budget stops a run long before
# (every step asks for at least one point, most of them new).
MAX_STEPS = 100_000


class _NelderMead(optx.NelderMead):
    """optimistix's NelderMead with its best/worst vertices read from the updated simplex (defect 2 above),
    ended by the objective's stop flag (its aux output, see "Budget")."""

    def terminate(self, fn, y, args, options, state, tags):
        done, result = super().terminate(fn, y, args, options, state, tags)
        # state.aux: the flag of the step's last evaluation (a shrink's batch
        # keeps none; the next step's evaluations then carry it).
        return done | state.aux, result

    def step(self, fn, y, args, options, state, tags):
        _, state, aux = super().step(fn, y, args, options, state, tags)
        f_best, _, i_best = state.best
        f_worst, _, i_worst = state.worst
        best = jtu.tree_map(lambda leaf: leaf[i_best], state.simplex)
        worst = jtu.tree_map(lambda leaf: leaf[i_worst], state.simplex)
        state = eqx.tree_at(lambda s: (s.best, s.worst), state, ((f_best, best, i_best), (f_worst, worst, i_worst)))
        return best, state, aux


def angle_map(u0: np.ndarray) -> tuple[np.ndarray, np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """(theta0, step signs, y -> u) for a start u0 in [0, 1]^d; see "Bounds" and "Initial simplex"."""
    u0 = np.asarray(u0, dtype=np.float64)
    theta0 = np.arccos(1.0 - 2.0 * u0)  # in [0, pi]
    sign = np.where(theta0 <= 0.5 * np.pi, 1.0, -1.0)  # towards the middle of the band

    def to_unit(y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=np.float64)
        return np.where(y == 0.0, u0, 0.5 * (1.0 - np.cos(theta0 + sign * y)))

    return theta0, sign, to_unit


def _x64():
    # jax.enable_x64 (a thread-local context manager) in current JAX; older
    # releases have it as jax.experimental.enable_x64.
    ctx = getattr(jax, "enable_x64", None)
    if ctx is None:  # pragma: no cover - JAX < 0.5
        from jax.experimental import enable_x64 as ctx
    return ctx(True)


class _Start:
    """One start's view for the callback: y -> u, the costs callable and the error it raised."""

    def __init__(self, to_unit: Callable[[np.ndarray], np.ndarray],
                 costs: Callable[[list[np.ndarray]], list[float]], d: int) -> None:
        self.to_unit = to_unit
        self.costs = costs
        self.d = d
        self.error: BaseException | None = None


def _warm_up_costs(points: list[np.ndarray]) -> list[float]:
    # A cheap bowl for the compiling call (see OptimistixNelderMead._compile).
    return [float(np.sum((p - 0.3) ** 2)) for p in points]


class OptimistixNelderMead:
    """A minimiser for grabtwin.calibrate.refine: ``(costs, x0) -> stop reason``; see the module docstring."""

    def __init__(self, settings: RefineSettings) -> None:
        self.settings = settings
        self.scale = 2.0 * settings.xatol / settings.fatol  # see "Tolerances"
        self.solver = _NelderMead(rtol=0.0, atol=2.0 * settings.xatol, rdelta=0.0, adelta=2.0 * settings.initial_step)
        self._lock = threading.Lock()  # guards _starts
        self._compile_lock = threading.Lock()  # one compiling call at a time
        self._starts: list[_Start] = []
        self._compiled: set[int] = set()

    def _objective(self, y, index):
        # Traced by JAX; the twin runs in _callback on the host. Returns (cost, stop flag).
        out = (jax.ShapeDtypeStruct((), jnp.float64), jax.ShapeDtypeStruct((), jnp.bool_))
        return jax.pure_callback(self._callback, out, y, index, vmap_method="expand_dims")

    def _callback(self, y, index) -> tuple[np.ndarray, np.ndarray]:
        # y: d scalars (one point) or d arrays of the batch size (a simplex under vmap).
        leaves = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in y))
        points = np.stack(leaves, axis=-1)
        shape = points.shape[:-1]
        start = self._starts[int(np.asarray(index).reshape(-1)[0])]
        if start.error is None:
            try:
                costs = start.costs([start.to_unit(v) for v in points.reshape(-1, points.shape[-1])])
                return (np.asarray(costs, dtype=np.float64) * self.scale).reshape(shape), np.zeros(shape, bool)
            except BaseException as exc:  # kept, re-raised by _solve once the solve has ended
                start.error = exc
        # Stopping: no evaluation; the cost is never reported (the best point is the runner's).
        return np.zeros(shape, np.float64), np.ones(shape, bool)

    def _register(self, start: _Start) -> int:
        with self._lock:
            self._starts.append(start)
            return len(self._starts) - 1

    def _solve(self, start: _Start) -> str:
        index = self._register(start)
        # d scalar leaves, not one vector: defect 1 in the module docstring.
        y0 = tuple(jnp.zeros((), dtype=jnp.float64) for _ in range(start.d))
        sol = optx.minimise(self._objective, self.solver, y0, args=jnp.asarray(index), has_aux=True,
                            max_steps=MAX_STEPS, throw=False)
        if start.error is not None:
            raise start.error  # _BudgetSpent or a stop request, from the costs callable
        if bool(sol.result == optx.RESULTS.successful):
            return "converged"
        if bool(sol.result == optx.RESULTS.nonlinear_max_steps_reached):
            return "max_steps"
        return str(optx.RESULTS[sol.result])

    def _compile(self, d: int) -> None:
        """Run the solver once on a cheap bowl, in this thread, before any start's real solve.

        The first call of a jitted function compiles and runs it under JAX's
        once-per-signature guard: a second thread calling it meanwhile waits
        for the first call to return. Were that first call a start's, its
        callback would wait for the coordinating thread, which waits for the
        second start's point: a deadlock. After one completed call the
        starts' solves run side by side.
        """
        with self._compile_lock:
            if d in self._compiled:
                return
            self._solve(_Start(angle_map(np.full(d, 0.5))[2], _warm_up_costs, d))
            self._compiled.add(d)

    def __call__(self, costs: Callable[[list[np.ndarray]], list[float]], x0: np.ndarray) -> str:
        x0 = np.asarray(x0, dtype=np.float64)
        with _x64(), jax.default_device(jax.devices("cpu")[0]):
            self._compile(x0.size)
            return self._solve(_Start(angle_map(x0)[2], costs, x0.size))
