"""Frequency-based fidelity FID of a simulation against a recording.

    FID = sum_i P_i (1 - df_i)^2,   df_i = min(1, |f_sim,i - f_real,i| / f_real,i)

over the recorded components i of all signals, with weights P_i >= 0 that
sum to 1. FID = 1 when every recorded component is reproduced at its
frequency, 0 when none is within 100 %. Only frequencies enter: amplitudes
depend on how hard the operator drove the machine, frequencies on the
machine (inertias, rope length and stiffness, oil stiffness) -- which is what
calibration adjusts. Simulated components with no recorded partner do not
count: the recording defines what must be reproduced.

Matching. Per signal, recorded and simulated components are paired one to
one by the Hungarian algorithm (:func:`scipy.optimize.linear_sum_assignment`)
maximising the gain P_i (1 - df_ij)^2, i.e. the pairing that maximises FID,
with the plain relative distance df_ij as a tie-breaker for weightless
components. Minimising the unweighted distance instead can hand the only
simulated component near a strong recorded mode to a weak neighbour and
leave the strong mode unmatched, a needlessly low FID. A recorded component
left without a partner counts df = 1.

A simulated component may stand in for a recorded one only if it carries
at least 1/MAX_POWER_SHARE_RATIO of the recorded one's share of its
signal's oscillation power. Without that gate a weak simulated artefact can
"match" the recorded swing while the simulated swing itself lies elsewhere:
a calibration found FID 0.997 for a model whose swing was 15 % off, its
dominant component left out of the score as an extra.

Default weights (:func:`default_weights`), designed for calibrating the swing:

* Every signal that has recorded components gets the same share. Signals are
  in different units (Pa, m), so their amplitudes cannot be weighed against
  each other, and each carries its own information (slew_dp: tangential
  swing and slew drive; luff_piston: radial swing and luff drive).
* Within a signal, a component's weight is its share of the signal's
  oscillation power, amplitude^2 / sum(amplitude^2) -- the P_i of the FID
  formula. The swing carries >= 95 % of the pressure signals' oscillation
  power in the sample logs, so FID is dominated by the swing modes, while
  weak components (harmonics, whose frequency estimates are also the least
  certain) still count a little.
* With ``swing_band_hz=(lo, hi)`` (e.g. from the pendulum length), the
  components inside the band share ``swing_share`` (default 0.8) of each
  signal's weight and the rest share the remainder, each group by power.
  This keeps the swing dominant even in a signal where another component is
  strong. A signal with components on one side of the band only gives them
  its whole share.

Weights depend on the recording only, so FID is a smooth function of the
simulated frequencies as long as the pairing does not change.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from grabtwin.spectra.components import Component

DEFAULT_SWING_SHARE = 0.8
# Power shares, not amplitudes: 10 is an amplitude share a factor ~3 apart,
# wide enough for a model that is still off before calibration.
MAX_POWER_SHARE_RATIO = 10.0

WeightSpec = None | Callable[[str, Component], float] | Mapping[str, Sequence[float]]


class FidelityError(ValueError):
    """Component sets or weights that FID cannot be computed from."""


@dataclass(frozen=True)
class ComponentMatch:
    signal: str
    f_real_hz: float
    f_sim_hz: float | None  # None: no simulated partner
    weight: float  # normalised: all matches' weights sum to 1
    df: float  # min(1, relative frequency error); 1 when unmatched
    # The pair's amplitudes (signal's unit, at the record's start) and damping
    # ratios: not part of FID, reported beside it (grabtwin.calibrate.swing_fidelity).
    a_real: float | None = None
    a_sim: float | None = None
    zeta_real: float | None = None
    zeta_sim: float | None = None


@dataclass(frozen=True)
class FidelityResult:
    fid: float
    matches: tuple[ComponentMatch, ...]


def _check_components(comps: Mapping[str, Sequence[Component]], which: str) -> None:
    if not isinstance(comps, Mapping):
        raise FidelityError(
            f"{which}: expected a mapping signal -> list of Component, got {type(comps).__name__}"
        )
    for signal, items in comps.items():
        for k, c in enumerate(items):
            f = getattr(c, "frequency_hz", None)
            if f is None or not (np.isfinite(f) and f > 0.0):
                raise FidelityError(
                    f"{which}[{signal!r}][{k}]: frequency_hz must be positive and finite, got {f!r}"
                )


def default_weights(
    real: Mapping[str, Sequence[Component]],
    *,
    swing_band_hz: tuple[float, float] | None = None,
    swing_share: float = DEFAULT_SWING_SHARE,
) -> dict[str, list[float]]:
    """Raw (unnormalised) default weights, per signal parallel to ``real`` (module docstring)."""
    if swing_band_hz is not None:
        lo, hi = (float(v) for v in swing_band_hz)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
            raise FidelityError(f"swing_band_hz must be (lo, hi) with 0 <= lo < hi, got {swing_band_hz!r}")
    if not (0.0 <= swing_share <= 1.0):
        raise FidelityError(f"swing_share must be in [0, 1], got {swing_share!r}")
    out: dict[str, list[float]] = {}
    for signal, comps in real.items():
        power = np.array([float(c.amplitude) ** 2 for c in comps])
        if comps and not (np.all(np.isfinite(power)) and power.sum() > 0.0):
            raise FidelityError(
                f"real[{signal!r}]: amplitudes must be finite and not all zero for power weights"
            )
        w = np.zeros(len(comps))
        if comps:
            if swing_band_hz is None:
                w = power / power.sum()
            else:
                inside = np.array([lo <= c.frequency_hz <= hi for c in comps])
                share_in = 1.0 if not (~inside).any() else 0.0 if not inside.any() else swing_share
                for group, share in ((inside, share_in), (~inside, 1.0 - share_in)):
                    if group.any():
                        w[group] = share * power[group] / power[group].sum()
        out[signal] = list(w)
    return out


def _raw_weights(
    real: Mapping[str, Sequence[Component]], weights: WeightSpec, swing_band_hz
) -> dict[str, np.ndarray]:
    if weights is None:
        return {
            s: np.asarray(w, dtype=float)
            for s, w in default_weights(real, swing_band_hz=swing_band_hz).items()
        }
    if swing_band_hz is not None:
        raise FidelityError(
            "swing_band_hz only shapes the default weights; it cannot be combined with explicit weights"
        )
    out: dict[str, np.ndarray] = {}
    if callable(weights):
        for signal, comps in real.items():
            out[signal] = np.array([float(weights(signal, c)) for c in comps])
    elif isinstance(weights, Mapping):
        for signal, comps in real.items():
            if not comps:
                out[signal] = np.zeros(0)
                continue
            if signal not in weights:
                raise FidelityError(f"weights: no entry for signal {signal!r} (give zeros to ignore it)")
            w = np.asarray(weights[signal], dtype=float)
            if w.shape != (len(comps),):
                raise FidelityError(
                    f"weights[{signal!r}]: expected {len(comps)} weights, one per recorded component, got shape {w.shape}"
                )
            out[signal] = w
    else:
        raise FidelityError(
            f"weights must be None, a callable (signal, component) -> float or a mapping signal -> weights, got {type(weights).__name__}"
        )
    # Explicit weights keep their scale across signals (normalised over all
    # signals together), so the caller decides how signals compare.
    for signal, w in out.items():
        if not np.all(np.isfinite(w)) or np.any(w < 0.0):
            raise FidelityError(f"weights[{signal!r}]: must be finite and >= 0, got {w.tolist()}")
    return out


def _power_share(components: Sequence[Component]) -> np.ndarray:
    power = np.array([c.amplitude for c in components], dtype=float) ** 2
    total = power.sum()
    return power / total if total > 0.0 else np.ones_like(power) / max(len(power), 1)


def _match_signal(
    signal: str, real: Sequence[Component], sim: Sequence[Component], w: np.ndarray
) -> list[ComponentMatch]:
    f_real = np.array([c.frequency_hz for c in real], dtype=float)
    f_sim = np.array([c.frequency_hz for c in sim], dtype=float)
    partner: dict[int, int] = {}
    if f_real.size and f_sim.size:
        df = np.minimum(1.0, np.abs(f_sim[None, :] - f_real[:, None]) / f_real[:, None])
        # Gain, not loss: a recorded component left unpaired costs its whole
        # weight, which a loss matrix over pairs alone would not see.
        gain = w[:, None] * (1.0 - df) ** 2 + 1e-9 * (1.0 - df)
        allowed = _power_share(sim)[None, :] * MAX_POWER_SHARE_RATIO >= _power_share(real)[:, None]
        gain = np.where(allowed, gain, -1.0)
        rows, cols = linear_sum_assignment(gain, maximize=True)
        # The assignment pairs as many as it can; a pair the gate forbids is no match.
        partner = {r: c for r, c in zip(rows.tolist(), cols.tolist()) if allowed[r, c]}
    matches = []
    for i, fr in enumerate(f_real):
        j = partner.get(i)
        seen = {"a_real": float(real[i].amplitude), "zeta_real": _zeta(real[i])}
        if j is None:
            matches.append(ComponentMatch(signal=signal, f_real_hz=float(fr), f_sim_hz=None, weight=float(w[i]),
                                          df=1.0, **seen))
        else:
            d = float(min(1.0, abs(f_sim[j] - fr) / fr))
            matches.append(ComponentMatch(signal=signal, f_real_hz=float(fr), f_sim_hz=float(f_sim[j]),
                                          weight=float(w[i]), df=d, a_sim=float(sim[j].amplitude),
                                          zeta_sim=_zeta(sim[j]), **seen))
    return matches


def _zeta(c: Component) -> float | None:
    return None if c.damping_ratio is None else float(c.damping_ratio)


def fidelity(
    real: Mapping[str, Sequence[Component]],
    sim: Mapping[str, Sequence[Component]],
    *,
    weights: WeightSpec = None,
    swing_band_hz: tuple[float, float] | None = None,
) -> FidelityResult:
    """FID of the simulated against the recorded components (module docstring).

    ``real``, ``sim``: signal -> components, as returned by
    :func:`grabtwin.spectra.signal_components`. A signal missing from ``sim``
    leaves all its recorded components unmatched.
    ``weights``: None (default weights, shaped by ``swing_band_hz``), a
    callable (signal, component) -> raw weight, or a mapping signal -> raw
    weights parallel to ``real[signal]``. Raw weights are normalised to sum 1
    over all recorded components.
    """
    _check_components(real, "real")
    _check_components(sim, "sim")
    raw = _raw_weights(real, weights, swing_band_hz)
    total = float(sum(w.sum() for w in raw.values()))
    if not total > 0.0:
        raise FidelityError(
            "the recorded components carry no weight (no components, or all weights zero): FID is undefined"
        )
    matches: list[ComponentMatch] = []
    for signal, comps in real.items():
        matches.extend(_match_signal(signal, comps, sim.get(signal, ()), raw[signal] / total))
    fid = float(sum(m.weight * (1.0 - m.df) ** 2 for m in matches))
    return FidelityResult(fid=min(max(fid, 0.0), 1.0), matches=tuple(matches))
