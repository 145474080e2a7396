"""Fidelity beyond the frequency: the swing's pressure gain and its decay,
recorded against simulated.

FID (grabtwin.calibrate.fidelity) scores frequencies only, as the source
design does. What the assistance builds on needs two more figures of each
swing direction: the soft sensor reads the swing's amplitude from a
pressure, so it needs the pressure per metre of grab swing; the damping
controller needs how fast the swing decays on its own.

A direction is a grab-motion signal and the pressure that carries it:

* tangential: ``grab_tangential`` and ``slew_dp`` (the slew drive holds the
  carriage against the swinging grab);
* radial: ``grab_radial`` and ``luff_piston``.

The direction's swing is the strongest component of its grab-motion signal
(the commissioning sensors) or, in a log without them, of its pressure.
Its **pressure gain** is the amplitude of the pressure's component at the
same frequency (within ``SAME_MODE_REL``) over the grab motion's amplitude
[Pa/m]; both amplitudes are at the start of the same record, so the ratio
does not depend on how hard the operator slewed. Its **damping ratio** is
the swing component's own.

Two scores in the FID's form, each in [0, 1], the directions that have the
figure in the recording weighing alike:

    gain fidelity  = sum_d P_d (1 - dg_d)^2,   dg_d = min(1, |g_sim - g_real| / g_real)
    decay fidelity = sum_d P_d (1 - dz_d)^2,   dz_d = min(1, |z_sim - z_real| / max(|z_real|, ZETA_SCALE_FLOOR))

A simulated direction with no component at the swing, or no damping
estimate for it, counts d = 1. The decay's scale has a floor: a radial
swing that decays at a damping ratio of 0.0005 would otherwise make an
error of 0.0005 count in full, below what the component fit resolves.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from grabtwin.spectra.components import Component

__all__ = [
    "DIRECTIONS",
    "SAME_MODE_REL",
    "ZETA_SCALE_FLOOR",
    "SwingComparison",
    "SwingFigure",
    "compare_swing",
    "swing_figures",
]

# direction -> (grab-motion signal, pressure signal)
DIRECTIONS: dict[str, tuple[str, str]] = {
    "tangential": ("grab_tangential", "slew_dp"),
    "radial": ("grab_radial", "luff_piston"),
}
# The pressure's component belongs to the grab's swing when their frequencies
# are this close: well inside the 1.5-2.7 % that separates the tangential and
# radial swings of the machines seen, well outside the fit's frequency error
# (0.14 % at 10 dB SNR, grabtwin/spectra).
SAME_MODE_REL = 0.01
# The component fit's damping ratio has a Cramer-Rao bound of 3e-4 to 1.1e-3
# rms on 10 dB records of a few swing periods (tests/test_spectra_components.py
# holds it to +-0.003 there); a recorded ratio below 0.002 is not resolved
# well enough to be a relative reference.
ZETA_SCALE_FLOOR = 0.002


@dataclass(frozen=True)
class SwingFigure:
    """One swing direction as a record shows it."""

    direction: str
    source: str  # the signal the swing was read from (grab motion, or the pressure without grab sensors)
    freq_hz: float
    zeta: float | None  # None: the fit did not confirm a damped component
    pressure_signal: str
    pressure_per_m: float | None  # [Pa/m]; None without grab motion, or no pressure component at the swing


def _strongest(components: Sequence[Component]) -> Component | None:
    return max(components, key=lambda c: c.amplitude) if components else None


def _at(components: Sequence[Component], freq_hz: float) -> Component | None:
    near = [c for c in components if abs(c.frequency_hz - freq_hz) <= SAME_MODE_REL * freq_hz]
    return _strongest(near)


def swing_figures(
    components: Mapping[str, Sequence[Component]], sources: Mapping[str, str] | None = None
) -> dict[str, SwingFigure]:
    """The swing figures of every direction that the components show.

    ``components``: signal -> components (grabtwin.spectra.signal_components).
    ``sources``: direction -> the signal to read its swing from; default the
    grab motion where present, else the pressure. A simulated record is read
    from the recorded one's sources, so that both sides are the same figure.
    """
    out: dict[str, SwingFigure] = {}
    for direction, (motion, pressure) in DIRECTIONS.items():
        source = (sources or {}).get(direction) or (motion if components.get(motion) else pressure)
        swing = _strongest(components.get(source, ()))
        if swing is None:
            continue
        gain = None
        if source == motion and swing.amplitude > 0.0:
            p = _at(components.get(pressure, ()), swing.frequency_hz)
            gain = None if p is None else float(p.amplitude / swing.amplitude)
        out[direction] = SwingFigure(
            direction=direction, source=source, freq_hz=float(swing.frequency_hz),
            zeta=None if swing.damping_ratio is None else float(swing.damping_ratio),
            pressure_signal=pressure, pressure_per_m=gain,
        )
    return out


@dataclass(frozen=True)
class SwingComparison:
    """Recorded against simulated, per direction; the two scores (None: no direction has the figure)."""

    real: dict[str, SwingFigure]
    sim: dict[str, SwingFigure]
    gain_fidelity: float | None
    decay_fidelity: float | None

    def rows(self) -> dict[str, dict[str, Any]]:
        """JSON-able, per direction."""
        out = {}
        for d, r in self.real.items():
            s = self.sim.get(d)
            g_r, g_s = r.pressure_per_m, None if s is None else s.pressure_per_m
            out[d] = {
                "source": r.source,
                "f_real_hz": r.freq_hz,
                "f_sim_hz": None if s is None else s.freq_hz,
                "zeta_real": r.zeta,
                "zeta_sim": None if s is None else s.zeta,
                "pressure_signal": r.pressure_signal,
                "pressure_per_m_real": g_r,
                "pressure_per_m_sim": g_s,
                "gain_ratio": None if g_r is None or g_s is None else g_s / g_r,
            }
        return out


def _score(errors: list[float]) -> float | None:
    return None if not errors else math.fsum((1.0 - e) ** 2 for e in errors) / len(errors)


def compare_swing(
    real_components: Mapping[str, Sequence[Component]], sim_components: Mapping[str, Sequence[Component]]
) -> SwingComparison:
    """The swing figures of a recording and of its simulation, and the two scores (module docstring)."""
    real = swing_figures(real_components)
    sim = swing_figures(sim_components, {d: f.source for d, f in real.items()})
    gain_err, decay_err = [], []
    for d, r in real.items():
        s = sim.get(d)
        if r.pressure_per_m is not None:
            g = None if s is None else s.pressure_per_m
            gain_err.append(1.0 if g is None else min(1.0, abs(g - r.pressure_per_m) / r.pressure_per_m))
        if r.zeta is not None:
            z = None if s is None else s.zeta
            scale = max(abs(r.zeta), ZETA_SCALE_FLOOR)
            decay_err.append(1.0 if z is None else min(1.0, abs(z - r.zeta) / scale))
    return SwingComparison(real=real, sim=sim, gain_fidelity=_score(gain_err), decay_fidelity=_score(decay_err))
