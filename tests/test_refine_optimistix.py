"""The two refiners (scipy, optimistix) on analytic bounded costs; the optimistix one through the
run store (resume without re-evaluation) and behind ``grabtwin calibrate --refiner``.

Analytic costs only, except one tiny end-to-end calibration for the option
(one factor, 3 design runs, 2 refinement evaluations). Each optimistix
refine() call compiles its solver once (one to two seconds).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from dataclasses import asdict, dataclass

import numpy as np
import pytest
from test_calibrate_analytic import coupling_matrix, optimum_unit, sample_base_values, sample_factors
from test_calibrate_cli import DS, LOG, ONE_FACTOR, TINY, _one_line_error

from grabtwin.calibrate.refine import REFINERS, RefineSettings, refine, split_budget

WIDTH = 0.35  # cost = z^T M z, z = (u - target) / WIDTH, as tests/test_calibrate_refine.py


class _Quadratic:
    def __init__(self, target: np.ndarray) -> None:
        self.target = np.asarray(target, dtype=float)
        self.m = coupling_matrix(self.target.size)
        self.points: list[np.ndarray] = []
        self.batch_sizes: list[int] = []

    def cost(self, u) -> float:
        z = (np.asarray(u) - self.target) / WIDTH
        return float(z @ self.m @ z)

    def __call__(self, points):
        self.points.extend(points)
        self.batch_sizes.append(len(points))
        return [self.cost(u) for u in points]


def _box_minimum(target: np.ndarray, m: np.ndarray, fixed: dict[int, float]) -> np.ndarray:
    """Minimiser of z^T M z over the box when the coordinates in ``fixed`` sit on their bounds (KKT, checked below)."""
    d = target.size
    free = [i for i in range(d) if i not in fixed]
    idx = list(fixed)
    z = np.zeros(d)
    z[idx] = [fixed[i] - target[i] for i in idx]
    z[free] = -np.linalg.solve(m[np.ix_(free, free)], m[np.ix_(free, idx)] @ z[idx])
    return target + z


# Optimum outside the box in coordinates 0 (above) and 2 (below): the box
# minimum lies on two bounds. And an interior optimum 0.03 from a bound.
D = 3
OUTSIDE = np.array([1.25, optimum_unit(D)[1], -0.15])
NEAR = np.array([0.97, *optimum_unit(D)[1:]])
CASES = {
    "on-bounds": (OUTSIDE, {0: 1.0, 2: 0.0}),
    "near-bound": (NEAR, {}),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("refiner", REFINERS)
def test_both_refiners_reach_the_bounded_optimum(refiner, case):
    target, fixed = CASES[case]
    f = _Quadratic(target)
    u_min = _box_minimum(target, f.m, fixed) if fixed else target
    assert np.all((u_min >= 0.0) & (u_min <= 1.0))
    grad = 2.0 * f.m @ (u_min - target) / WIDTH**2
    for i, bound in fixed.items():  # KKT: the gradient pushes out of the box at each active bound
        assert grad[i] * (1.0 if bound == 0.0 else -1.0) > 0.0
    assert np.allclose(np.delete(grad, list(fixed)), 0.0, atol=1e-12)

    settings = RefineSettings(xatol=1e-6, fatol=1e-12, refiner=refiner)
    starts = [(np.full(D, s), f.cost(np.full(D, s))) for s in (0.2, 0.9)]
    out = refine(f, starts, split_budget(1200, 2), settings)
    pts = np.array(f.points)
    assert pts.min() >= 0.0 and pts.max() <= 1.0  # every evaluated point inside the bounds
    # Tolerance from the termination criteria. At termination every vertex is
    # within xatol = 1e-6 of the best and every cost within fatol = 1e-12; on
    # a non-degenerate simplex around the (smooth, or at a bound: smooth in the
    # optimistix refiner's angles) minimum that leaves a cost gap of order
    # fatol + lambda_max (xatol / WIDTH)^2 ~ 4e-11. Nelder-Mead guarantees no
    # convergence, so the test allows 25 times that: 1e-9. The cost is
    # strongly convex (lambda_min(M) > 0.6) and u_min minimises it over the
    # box, so cost(u) - cost(u_min) >= (0.6 / WIDTH^2) |u - u_min|^2: a gap
    # below 1e-9 puts u within WIDTH * sqrt(1e-9 / 0.6) = 1.4e-5 of u_min.
    lam = np.linalg.eigvalsh(f.m).min()
    assert lam > 0.6
    for o in out:
        assert o.stop_reason == "converged", o
        gap = o.best_cost - f.cost(u_min)
        assert -1e-15 <= gap < 1e-9, o
        assert np.max(np.abs(np.array(o.best_x) - u_min)) < WIDTH * np.sqrt(1e-9 / lam)
    for i, bound in fixed.items():
        assert all(abs(o.best_x[i] - bound) < 1.4e-5 for o in out)


def test_optimistix_budget_is_exact_and_a_simplex_is_one_batch():
    d = 4
    f = _Quadratic(optimum_unit(d))
    u0 = np.full(d, 0.5)
    (o,) = refine(f, [(u0, f.cost(u0))], [23], RefineSettings(refiner="optimistix"))
    assert o.evaluations == 23 == len(f.points)  # the start point is not re-evaluated
    assert o.stop_reason == "budget"
    assert len({p.tobytes() for p in f.points}) == len(f.points)  # repeats come from the cache
    assert f.batch_sizes[0] == d  # the initial simplex: its d new vertices in one round
    assert o.best_cost < o.cost0


def test_optimistix_error_in_cost_is_raised_and_threads_stop():
    def bad(points):
        raise KeyboardInterrupt  # e.g. Ctrl-C while the executor waits

    before = threading.active_count()
    with pytest.raises(KeyboardInterrupt):
        refine(bad, [(np.full(3, 0.5), 1.0), (np.full(3, 0.4), 1.0)], [10, 10], RefineSettings(refiner="optimistix"))
    assert threading.active_count() == before


def test_angle_map_keeps_the_start_and_the_bounds():
    from grabtwin.calibrate.refine_optimistix import angle_map

    u0 = np.array([0.0, 0.3, 0.5, 0.95, 1.0])
    theta0, sign, to_unit = angle_map(u0)
    assert to_unit(np.zeros(5)).tobytes() == u0.tobytes()  # the design point itself, bit for bit
    y = np.random.default_rng(0).normal(0.0, 5.0, (200, 5))
    u = np.array([to_unit(v) for v in y])
    assert u.min() >= 0.0 and u.max() <= 1.0
    # Initial steps (2 * initial_step in angle) move u by at most initial_step, towards mid-band.
    step = np.array([to_unit(np.eye(5)[i] * 0.2)[i] for i in range(5)]) - u0
    assert np.all(np.abs(step) <= 0.1 + 1e-12) and np.all(np.sign(step) == np.sign(0.5 - u0 + 1e-9))
    assert abs(step[2]) == pytest.approx(0.5 * np.sin(0.2), rel=1e-12)  # ~ initial_step at mid-band


# --- through the run store -------------------------------------------------------
@dataclass(frozen=True)
class _Objective:
    """The analytic FID of tests/test_calibrate_analytic.py; records executions; Ctrl-C at the n-th one."""

    factors: tuple
    log: list
    interrupt_at: int | None = None

    def __call__(self, params):
        from test_calibrate_analytic import AnalyticObjective

        from grabtwin.calibrate.store import param_hash

        if self.interrupt_at is not None and len(self.log) == self.interrupt_at:
            raise KeyboardInterrupt
        self.log.append(param_hash(params))
        return AnalyticObjective(self.factors)(params)


def _calibrate(store_path, objective, factors, refiner="optimistix"):
    from grabtwin.calibrate.calibration import calibration_key, run_calibration
    from grabtwin.calibrate.store import RunStore

    key = calibration_key(datasheet_values=sample_base_values(), log_files=[], factors=factors, design="lhs",
                          runs=8, seed=1, backend="analytic", hydraulics_mode="none")
    with RunStore(store_path, key) as store:
        return run_calibration(objective, factors, sample_base_values(), store=store, design="lhs", runs=8,
                               seed=1, refine_evaluations=16, refine_starts=2,
                               refine_settings=RefineSettings(refiner=refiner))


def test_optimistix_refinement_resumes_from_the_store_without_re_evaluating(tmp_path):
    from grabtwin.calibrate.store import StoreError

    factors = sample_factors(3)
    ref_log: list = []
    reference = _calibrate(tmp_path / "ref.sqlite", _Objective(factors, ref_log), factors)
    assert reference.refine_runs == 16 and reference.best_phase == "refine"
    assert len(ref_log) == len(set(ref_log)) == 1 + 8 + 16

    first: list = []
    with pytest.raises(KeyboardInterrupt):  # interrupted in the refinement, 6 of its runs stored
        _calibrate(tmp_path / "runs.sqlite", _Objective(factors, first, interrupt_at=1 + 8 + 6), factors)
    second: list = []
    resumed = _calibrate(tmp_path / "runs.sqlite", _Objective(factors, second), factors)
    assert not set(first) & set(second)  # nothing stored was evaluated again
    assert len(first) + len(second) == len(ref_log) and set(first) | set(second) == set(ref_log)
    doc = lambda o: {k: v for k, v in asdict(o).items() if k != "executed_now"}  # noqa: E731
    assert doc(resumed) == doc(reference)
    # Rerun once more: all from the store.
    third: list = []
    assert doc(_calibrate(tmp_path / "runs.sqlite", _Objective(factors, third), factors)) == doc(reference)
    assert third == []
    # The other refiner would replay another trajectory over these runs: refused, naming the stored one.
    with pytest.raises(StoreError, match="refinement run.* of the optimistix refiner, not scipy"):
        _calibrate(tmp_path / "runs.sqlite", _Objective(factors, []), factors, refiner="scipy")


# --- the option -------------------------------------------------------------------
def test_cli_refiner_option_is_used_and_recorded(tmp_path, capsys):
    from grabtwin.cli import main

    factors = tmp_path / "factors.toml"
    factors.write_text(ONE_FACTOR)
    out = tmp_path / "cal"
    args = ["calibrate", DS, LOG, "--out", str(out), "--factors", str(factors), *TINY, "--refiner", "optimistix"]
    assert main(args) == 0
    assert "refinement 2 (optimistix)" in capsys.readouterr().out
    result = json.loads((out / "result.json").read_text())
    assert result["settings"]["refiner"] == "optimistix"
    assert result["runs_by_phase"]["refine"] == 2


def test_cli_refiner_bad_value_is_one_line_exit_2(tmp_path, capsys):
    from grabtwin.cli import main

    rc = main(["calibrate", DS, LOG, "--out", str(tmp_path / "out"), "--refiner", "powell"])
    _one_line_error(capsys, rc, "--refiner must be one of scipy, optimistix (got 'powell')")
    assert not (tmp_path / "out").exists()


def test_api_refiner_bad_value_names_the_keyword(tmp_path):
    import grabtwin
    from grabtwin.calibrate.api import CalibrateInputError

    with pytest.raises(CalibrateInputError, match=r"^refiner must be one of scipy, optimistix \(got 'nm'\)$"):
        grabtwin.calibrate(DS, [LOG], tmp_path / "cal", refiner="nm")
    with pytest.raises(ValueError, match="refiner must be one of"):
        RefineSettings(refiner="nm")


def test_default_path_does_not_import_jax():
    code = ("import sys, grabtwin, grabtwin.calibrate.api, grabtwin.calibrate.command, "
            "grabtwin.calibrate.calibration, grabtwin.calibrate.refine; "
            "print(sorted(m for m in ('jax', 'optimistix') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
