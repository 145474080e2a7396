"""Designs of experiments over calibration factors.

Every design is built in normalised coordinates u in [0, 1]^d and mapped to
values by ``Factor.from_unit``, so log-scaled factors are spread evenly in
log(value) and every point lies inside the factor bounds by construction.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from grabtwin.calibrate.factors import Factor, factor_values

__all__ = ["DESIGN_KINDS", "DesignError", "design_points", "full_factorial", "latin_hypercube"]

DESIGN_KINDS = ("full", "lhs")


class DesignError(ValueError):
    """A design cannot be built from the given factors/settings."""


def _check_factors(factors: Sequence[Factor]) -> None:
    if not factors:
        raise DesignError("a design needs at least one factor")
    keys = [f.key for f in factors]
    duplicates = sorted({k for k in keys if keys.count(k) > 1})
    if duplicates:
        raise DesignError(f"factor keys appear more than once: {duplicates}")


def full_factorial(factors: Sequence[Factor], max_runs: int = 100_000) -> list[dict[str, float]]:
    """Every combination of each factor's ``levels`` evenly spaced levels (ends included).

    Order: the last factor varies fastest (itertools.product). ``max_runs``
    guards against a design that would take days: 10 factors at 3 levels is
    already 59 049 simulations.
    """
    _check_factors(factors)
    count = math.prod(f.levels for f in factors)
    if count > max_runs:
        raise DesignError(
            f"full factorial of {len(factors)} factors has {count} runs, more than max_runs={max_runs}; "
            "use fewer levels/factors or a Latin hypercube"
        )
    grids = [np.linspace(0.0, 1.0, f.levels) for f in factors]
    return [factor_values(factors, u) for u in itertools.product(*grids)]


def latin_hypercube(factors: Sequence[Factor], runs: int, seed: int) -> list[dict[str, float]]:
    """``runs`` points of a scrambled Latin hypercube, deterministic for a given seed.

    Each factor's interval is cut into ``runs`` equal strata (in log(value)
    for log-scaled factors) and every stratum holds exactly one point.
    """
    _check_factors(factors)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise DesignError(f"runs must be an integer >= 1, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise DesignError(f"seed must be an integer, got {seed!r}")
    # Imported here: scipy.stats takes ~1 s to import, and every spawned
    # executor worker imports this package only to run the objective.
    from scipy.stats import qmc

    sampler = qmc.LatinHypercube(d=len(factors), rng=np.random.default_rng(seed))
    unit = sampler.random(runs)
    return [factor_values(factors, row) for row in unit]


def design_points(
    kind: str, factors: Sequence[Factor], runs: int | None = None, seed: int = 0
) -> list[dict[str, float]]:
    """Dispatch on the design kind: 'full' (runs must be None) or 'lhs' (runs required)."""
    if kind == "full":
        if runs is not None:
            raise DesignError("a full-factorial design has its run count from the factor levels; do not give runs")
        return full_factorial(factors)
    if kind == "lhs":
        if runs is None:
            raise DesignError("a Latin hypercube design needs runs")
        return latin_hypercube(factors, runs, seed)
    raise DesignError(f"unknown design kind {kind!r}; expected one of {DESIGN_KINDS}")
