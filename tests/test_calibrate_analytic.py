"""Analytic stand-in for the simulator objective, shared by the calibration tests.

FID(p) = exp(-q),  q = z^T M z,  z_i = u_i(p_i) - u_i*,

with u the factors' normalised coordinates (log-scaled where the factor is)
and M symmetric positive definite with off-diagonal coupling (condition
number ~ 9), so the optimiser must follow a tilted, elongated valley like a
real FID, whose parameters trade off (inertia vs. bulk modulus in a
natural frequency). The optimum FID = 1 is at u*, strictly inside the bounds.

This module also tests the reference itself, so that the other tests can
rely on where its optimum is.
"""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from grabtwin.calibrate.factors import Factor, default_factors
from grabtwin.calibrate.store import param_hash
from grabtwin.io.datasheet import Datasheet, flat_values, load_datasheet

SAMPLE_DATASHEET = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"


def sample_datasheet() -> Datasheet:
    return load_datasheet(SAMPLE_DATASHEET)


def sample_factors(n: int) -> tuple[Factor, ...]:
    """The first n packaged default factors of the sample machine (real keys, bounds and log scales)."""
    return default_factors(sample_datasheet())[:n]


def sample_base_values() -> dict:
    return flat_values(sample_datasheet())


def coupling_matrix(d: int) -> np.ndarray:
    """SPD: diagonal weights 1 ... 4 plus a +-0.4 coupling of neighbours, eigenvalues in about [0.6, 5]."""
    m = np.diag(np.linspace(1.0, 4.0, d))
    for i in range(d - 1):
        c = 0.4 * math.sqrt(m[i, i] * m[i + 1, i + 1]) * (1 if i % 2 == 0 else -1)
        m[i, i + 1] = m[i + 1, i] = c
    return m


def optimum_unit(d: int) -> np.ndarray:
    """u*: spread over the interior, away from the bounds and from the LHS grid."""
    return np.array([0.23 + 0.53 * ((0.618034 * (i + 1)) % 1.0) for i in range(d)])


@dataclass(frozen=True)
class AnalyticObjective:
    """Picklable objective. Optional test hooks:

    side_channel: file that gets "<tag> <param_hash>" appended when an evaluation
        completes, to count executions across processes;
    kill_at: SIGKILL the evaluating process when the side channel already holds
        this many lines (a crash at a deterministic point of the calibration);
    fail_above: raise in the objective where u_0 > fail_above (a diverging simulation);
    crash_above: os._exit the worker where u_0 > crash_above (a native crash);
    sleep_s: pretend to take this long, so that a test can kill a calibration mid-design.
    """

    factors: tuple[Factor, ...]
    width: float = 0.35  # q = 1 (FID = e^-1) about 0.35 of the ranges from u*
    side_channel: str | None = None
    tag: str = ""
    kill_at: int | None = None
    fail_above: float | None = None
    crash_above: float | None = None
    sleep_s: float = 0.0

    def unit(self, params: dict) -> np.ndarray:
        return np.array([f.to_unit(params[f.key]) for f in self.factors])

    def __call__(self, params: dict) -> tuple[float, dict]:
        if self.kill_at is not None and self.side_channel is not None:
            done = Path(self.side_channel).read_text().count("\n") if os.path.exists(self.side_channel) else 0
            if done == self.kill_at:
                os.kill(os.getpid(), signal.SIGKILL)
        if self.sleep_s:
            time.sleep(self.sleep_s)
        u = self.unit(params)
        if self.fail_above is not None and u[0] > self.fail_above:
            raise FloatingPointError(f"simulated divergence at u0 = {u[0]:.3f}")
        if self.crash_above is not None and u[0] > self.crash_above:
            os._exit(3)
        d = len(self.factors)
        z = (u - optimum_unit(d)) / self.width
        q = float(z @ coupling_matrix(d) @ z)
        if self.side_channel is not None:
            with open(self.side_channel, "a") as fh:
                fh.write(f"{self.tag} {param_hash(params)}\n")
        return math.exp(-q), {"q": q}


def optimum_parameters(factors: tuple[Factor, ...]) -> dict[str, float]:
    return {f.key: f.from_unit(u) for f, u in zip(factors, optimum_unit(len(factors)))}


# --- tests of the reference itself ---------------------------------------------
def test_reference_optimum_is_inside_and_unique():
    for d in (2, 3, 4, 10):
        eig = np.linalg.eigvalsh(coupling_matrix(d))
        assert eig.min() > 0.3, "M must be positive definite for a unique optimum"
        u = optimum_unit(d)
        assert np.all((u > 0.2) & (u < 0.8))


def test_reference_fid_is_one_at_optimum_and_lower_elsewhere():
    factors = sample_factors(4)
    obj = AnalyticObjective(factors)
    best = optimum_parameters(factors)
    fid, _ = obj(best)
    # to_unit(from_unit(u)) round trips to ~1e-16; q is then ~1e-30.
    assert fid == pytest.approx(1.0, abs=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.uniform(0, 1, 4)
        assert obj({f.key: f.from_unit(x) for f, x in zip(factors, u)})[0] < 1.0 - 1e-6
