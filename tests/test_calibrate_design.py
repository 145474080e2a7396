"""Designs of experiments: shapes, bounds, stratification, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from grabtwin.calibrate.design import (
    DesignError,
    design_points,
    full_factorial,
    latin_hypercube,
)
from grabtwin.calibrate.factors import Factor

FACTORS = (
    Factor("upper_carriage.slew_inertia_kg_m2", 6.0e5, 1.5e6, levels=3, log_scale=True),
    Factor("grab.com_below_attachment_m", 2.5, 4.0, levels=2),
    Factor("cable.axial_stiffness_n", 1.0e7, 5.0e7, levels=4, log_scale=True),
)


def test_full_factorial_has_every_level_combination():
    points = full_factorial(FACTORS)
    assert len(points) == 3 * 2 * 4
    assert all(set(p) == {f.key for f in FACTORS} for p in points)
    assert len({tuple(p.values()) for p in points}) == 24  # all distinct
    inertia = sorted({p["upper_carriage.slew_inertia_kg_m2"] for p in points})
    # Log-scaled levels: geometric middle sqrt(6e5 * 1.5e6) = 948 683 kg m^2, ends exact.
    assert inertia[0] == 6.0e5 and inertia[2] == 1.5e6
    assert inertia[1] == pytest.approx(np.sqrt(6.0e5 * 1.5e6), rel=1e-12)
    com = sorted({p["grab.com_below_attachment_m"] for p in points})
    assert com == [2.5, 4.0]
    assert len({p["cable.axial_stiffness_n"] for p in points}) == 4


def test_full_factorial_refuses_huge_designs():
    many = tuple(Factor(f"grab.k{i}", 1.0, 2.0, levels=3) for i in range(12))  # 3^12 = 531 441
    with pytest.raises(DesignError, match="531441 runs"):
        full_factorial(many)


def test_latin_hypercube_bounds_strata_and_determinism():
    runs = 40
    points = latin_hypercube(FACTORS, runs, seed=7)
    assert len(points) == runs
    for f in FACTORS:
        values = np.array([p[f.key] for p in points])
        assert values.min() >= f.low and values.max() <= f.high
        # Latin hypercube: exactly one point in each of the `runs` equal strata
        # of the normalised (log for log-scaled factors) coordinate.
        u = np.array([f.to_unit(v) for v in values])
        strata = np.floor(u * runs).astype(int).clip(0, runs - 1)
        assert sorted(strata) == list(range(runs))
    assert latin_hypercube(FACTORS, runs, seed=7) == points
    assert latin_hypercube(FACTORS, runs, seed=8) != points


def test_latin_hypercube_log_scale_spreads_evenly_in_log():
    f = (Factor("cable.axial_stiffness_n", 1.0e6, 1.0e8, log_scale=True),)
    values = np.array([p[f[0].key] for p in latin_hypercube(f, 100, seed=0)])
    # Even in log10 over [6, 8]: half the points below the geometric mean 1e7
    # (exactly 50: one point per stratum, 50 strata on each side).
    assert np.sum(values < 1.0e7) == 50


def test_design_dispatch_and_errors():
    assert design_points("full", FACTORS) == full_factorial(FACTORS)
    assert design_points("lhs", FACTORS, 5, 3) == latin_hypercube(FACTORS, 5, 3)
    with pytest.raises(DesignError, match="needs runs"):
        design_points("lhs", FACTORS)
    with pytest.raises(DesignError, match="do not give runs"):
        design_points("full", FACTORS, 10)
    with pytest.raises(DesignError, match="unknown design kind"):
        design_points("sobol", FACTORS, 8)
    with pytest.raises(DesignError, match="more than once"):
        latin_hypercube(FACTORS + FACTORS[:1], 5, 0)
    with pytest.raises(DesignError, match="runs must be"):
        latin_hypercube(FACTORS, 0, 0)
