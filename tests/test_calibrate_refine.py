"""Bounded Nelder-Mead refinement on analytic costs with known minima."""

from __future__ import annotations

import numpy as np
import pytest
from test_calibrate_analytic import coupling_matrix, optimum_unit

from grabtwin.calibrate.refine import RefineSettings, refine, split_budget


class _Quadratic:
    """cost(u) = z^T M z, z = (u - u*) / 0.35: the analytic FID's 1 - exp(-q) ~ q near u*."""

    def __init__(self, target: np.ndarray) -> None:
        self.target = target
        self.m = coupling_matrix(target.size)
        self.points: list[np.ndarray] = []
        self.batch_sizes: list[int] = []

    def cost(self, u: np.ndarray) -> float:
        z = (u - self.target) / 0.35
        return float(z @ self.m @ z)

    def __call__(self, points: list[np.ndarray]) -> list[float]:
        self.points.extend(points)
        self.batch_sizes.append(len(points))
        return [self.cost(u) for u in points]


def test_converges_to_interior_optimum_from_two_starts():
    d = 4
    f = _Quadratic(optimum_unit(d))
    starts = [(np.full(d, 0.5), f.cost(np.full(d, 0.5))), (np.full(d, 0.9), f.cost(np.full(d, 0.9)))]
    out = refine(f, starts, split_budget(600, 2), RefineSettings(xatol=1e-5, fatol=1e-10))
    assert len(out) == 2
    for o in out:
        assert o.best_cost < o.cost0
        # cost = z^T M z >= lambda_min |z|^2 with lambda_min ~ 0.6 and z = du / 0.35:
        # cost < 1e-8 bounds |du| < 0.35 * sqrt(1e-8 / 0.6) = 4.5e-5.
        assert o.best_cost < 1e-8
        assert np.max(np.abs(np.array(o.best_x) - optimum_unit(d))) < 5e-5
        assert o.stop_reason == "converged"
    # Lockstep rounds: never more points per round than starts.
    assert max(f.batch_sizes) == 2


def test_budget_is_exact_and_bounds_are_respected():
    d = 6
    # Optimum outside the box in two coordinates: the constrained minimum is on the bound.
    target = optimum_unit(d).copy()
    target[0], target[3] = 1.3, -0.2
    f = _Quadratic(target)
    u0 = np.full(d, 0.5)
    out = refine(f, [(u0, f.cost(u0))], [57], RefineSettings())
    (o,) = out
    assert o.evaluations == 57 == len(f.points)  # the start point is not re-evaluated
    assert o.stop_reason == "budget"
    pts = np.array(f.points)
    assert pts.min() >= 0.0 and pts.max() <= 1.0
    assert o.best_cost < o.cost0
    # Distinct points only: clipping to the bounds makes repeats, which are not re-evaluated.
    assert len({p.tobytes() for p in f.points}) == len(f.points)
    # With more budget the bound-constrained optimum is found: u0 -> 1, u3 -> 0.
    f2 = _Quadratic(target)
    (o2,) = refine(f2, [(u0, f2.cost(u0))], [1500], RefineSettings(xatol=1e-6, fatol=1e-12))
    assert o2.best_x[0] == pytest.approx(1.0, abs=1e-3) and o2.best_x[3] == pytest.approx(0.0, abs=1e-3)


def test_refinement_is_deterministic():
    d = 5
    runs = []
    for _ in range(2):
        f = _Quadratic(optimum_unit(d))
        starts = [(np.full(d, s), f.cost(np.full(d, s))) for s in (0.2, 0.5, 0.8)]
        out = refine(f, starts, split_budget(90, 3), RefineSettings())
        runs.append((out, [p.tobytes() for p in f.points]))
    assert runs[0] == runs[1]


def test_error_in_cost_is_raised_and_threads_stop():
    import threading

    def bad(points):
        raise KeyboardInterrupt  # e.g. Ctrl-C while the executor waits

    before = threading.active_count()
    with pytest.raises(KeyboardInterrupt):
        refine(bad, [(np.full(3, 0.5), 1.0), (np.full(3, 0.4), 1.0)], [10, 10])
    assert threading.active_count() == before


def test_split_budget():
    assert split_budget(10, 3) == [4, 3, 3]
    assert split_budget(2, 3) == [1, 1, 0]
    assert sum(split_budget(101, 7)) == 101
