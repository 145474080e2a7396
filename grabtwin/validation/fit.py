"""Least-squares fit of a few damped sinusoids to a clean simulated signal.

For validation only: the signals are noise-free simulations whose mode
frequencies are known roughly in advance (from a closed form), so a
nonlinear least-squares fit seeded there resolves each mode's frequency,
amplitude and decay to far better than the tolerances checked (1e-5 relative
on the frequency over a few periods), with no windowing or bin effects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize


@dataclass(frozen=True)
class FittedMode:
    frequency_hz: float
    amplitude: float  # at t = t[0]
    decay_per_s: float  # sigma in A exp(-sigma (t - t0)); > 0 decays

    def amplitude_ratio(self, duration_s: float) -> float:
        return math.exp(-self.decay_per_s * duration_s)


def fit_damped_modes(t: np.ndarray, x: np.ndarray, frequency_guesses_hz: list[float]) -> list[FittedMode]:
    t = np.asarray(t, float) - t[0]
    x = np.asarray(x, float)
    n = len(frequency_guesses_hz)

    def model(p):
        y = np.full_like(t, p[-1])
        for k in range(n):
            f, a, b, s = p[4 * k: 4 * k + 4]
            e = np.exp(-s * t)
            y += e * (a * np.cos(2 * math.pi * f * t) + b * np.sin(2 * math.pi * f * t))
        return y

    # Seed the linear amplitudes by linear least squares at the guessed
    # frequencies, then refine everything together.
    basis = [np.ones_like(t)]
    for f in frequency_guesses_hz:
        basis += [np.cos(2 * math.pi * f * t), np.sin(2 * math.pi * f * t)]
    coef, *_ = np.linalg.lstsq(np.column_stack(basis), x, rcond=None)
    p0 = []
    for k, f in enumerate(frequency_guesses_hz):
        p0 += [f, coef[1 + 2 * k], coef[2 + 2 * k], 0.0]
    p0.append(coef[0])
    scale = max(np.max(np.abs(x - coef[0])), 1e-12)
    res = optimize.least_squares(lambda p: (model(p) - x) / scale, p0, method="lm", xtol=1e-14, ftol=1e-14)
    p = res.x
    return [
        FittedMode(float(p[4 * k]), float(math.hypot(p[4 * k + 1], p[4 * k + 2])), float(p[4 * k + 3]))
        for k in range(n)
    ]
