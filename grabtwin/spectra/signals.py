"""Oscillation components of a whole log: segment, signals, components.

The signals (names are the keys of the result):

* ``slew_dp`` = p_slew_a - p_slew_b [Pa]: the slew drive holds the carriage
  against the torque of the tangentially swinging grab.
* ``luff_piston`` = p_luff_piston [Pa]: the mast cylinders carry the boom and
  the rope pull, which the radial swing modulates (at the swing frequency and
  twice it).
* ``luff_rod`` = p_luff_rod [Pa] (available, not in the default set: it
  carries the same content as the piston side).
* ``grab_tangential``, ``grab_radial`` [m]: grab position from the logged
  grab_x, grab_y (commissioning sensors), relative to the slew axis (the
  world origin), projected on the directions across and along the boom at
  the segment's slew angle. Only when grab_x and grab_y are logged; a log
  without them simply has no such entries.

Tangential and radial swing are distinct modes with slightly different
frequencies (the grab's inertia about its two horizontal axes differs), so
``slew_dp`` goes with ``grab_tangential`` and ``luff_piston`` with
``grab_radial``.

Pressure dropouts (NaN) are bridged by linear interpolation when short
(``max_dropout_s``, default 0.25 s, see :mod:`grabtwin.spectra.preprocess`)
and announced by a ``DropoutWarning``; longer ones are an error naming the
signal and its columns. A rate column that is absent is derived from its position column
with :func:`numpy.gradient`; the segment detector's smoothing absorbs the
quantisation noise that differencing creates.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .components import Component, oscillation_components
from .preprocess import SpectraInputError
from .segments import free_oscillation_segments

DEFAULT_SIGNALS: tuple[str, ...] = ("slew_dp", "luff_piston", "grab_tangential", "grab_radial")
KNOWN_SIGNALS: tuple[str, ...] = ("slew_dp", "luff_piston", "luff_rod", "grab_tangential", "grab_radial")
# Signals that are skipped, not an error, when their columns are not logged.
OPTIONAL_SIGNALS: frozenset[str] = frozenset({"grab_tangential", "grab_radial"})
_SIGNAL_COLUMNS: dict[str, tuple[str, ...]] = {
    "slew_dp": ("p_slew_a", "p_slew_b"),
    "luff_piston": ("p_luff_piston",),
    "luff_rod": ("p_luff_rod",),
    "grab_tangential": ("grab_x", "grab_y", "slew_angle"),
    "grab_radial": ("grab_x", "grab_y", "slew_angle"),
}
_SIGNAL_LABEL: dict[str, str] = {
    "slew_dp": "slew_dp = p_slew_a - p_slew_b",
    "luff_piston": "p_luff_piston",
    "luff_rod": "p_luff_rod",
    "grab_tangential": "grab_tangential (from grab_x, grab_y)",
    "grab_radial": "grab_radial (from grab_x, grab_y)",
}
_RATE_OF = {"slew_rate": "slew_angle", "luff_rate": "luff_angle", "cable_rate": "cable_length"}


def _get(columns: Mapping[str, Any], name: str, n: int) -> np.ndarray:
    if name not in columns:
        raise SpectraInputError(f"column {name!r} is missing from the log columns")
    a = np.asarray(columns[name], dtype=float)
    if a.shape != (n,):
        raise SpectraInputError(f"column {name!r}: expected {n} samples like 'time', got shape {a.shape}")
    return a


def _time(columns: Mapping[str, Any]) -> np.ndarray:
    if "time" not in columns:
        raise SpectraInputError("column 'time' is missing from the log columns")
    t = np.asarray(columns["time"], dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise SpectraInputError(f"column 'time': expected a 1-D array of >= 2 samples, got shape {t.shape}")
    return t


def joint_rate(columns: Mapping[str, Any], rate: str) -> np.ndarray | None:
    """A logged rate, or its derivative from the position column, or None.

    None only for ``cable_rate`` when neither it nor ``cable_length`` is
    present (slew and luff positions are required by the log contract).
    """
    t = _time(columns)
    if rate in columns:
        return _get(columns, rate, t.size)
    position = _RATE_OF[rate]
    if position not in columns and rate == "cable_rate":
        return None
    return np.gradient(_get(columns, position, t.size), t)


def free_segments(columns: Mapping[str, Any], **segment_options) -> list[tuple[float, float]]:
    """:func:`free_oscillation_segments` on a log's columns (rates derived if absent)."""
    t = _time(columns)
    return free_oscillation_segments(
        t,
        joint_rate(columns, "slew_rate"),
        joint_rate(columns, "luff_rate"),
        joint_rate(columns, "cable_rate"),
        **segment_options,
    )


def longest_free_segment(columns: Mapping[str, Any], **segment_options) -> tuple[float, float]:
    """The longest free-oscillation segment; an error when the log has none.

    The longest, rather than several combined: the estimator's variance falls
    with the cube of the record length, so one long record beats two short
    ones, and joining records across a motion would splice two different
    decays.
    """
    segs = free_segments(columns, **segment_options)
    if not segs:
        raise SpectraInputError(
            "no free-oscillation segment in the log: the joints never rest long enough after a motion (see grabtwin.spectra.segments for the thresholds)"
        )
    return max(segs, key=lambda s: (s[1] - s[0], s[0]))


def signal_values(columns: Mapping[str, Any], signal: str, mask: np.ndarray) -> np.ndarray | None:
    """Samples of ``signal`` where ``mask``; None if an optional signal is not logged."""
    if signal not in _SIGNAL_COLUMNS:
        raise SpectraInputError(f"unknown signal {signal!r}; known: {', '.join(KNOWN_SIGNALS)}")
    needed = _SIGNAL_COLUMNS[signal]
    if signal in OPTIONAL_SIGNALS and not all(c in columns for c in needed):
        return None
    n = mask.size
    if signal == "slew_dp":
        return (_get(columns, "p_slew_a", n) - _get(columns, "p_slew_b", n))[mask]
    if signal in ("luff_piston", "luff_rod"):
        return _get(columns, "p_" + signal, n)[mask]
    x, y = _get(columns, "grab_x", n)[mask], _get(columns, "grab_y", n)[mask]
    # The carriage rests during the segment; its median angle is the boom's
    # direction, robust to the encoder's last-digit flicker.
    phi = float(np.median(_get(columns, "slew_angle", n)[mask]))
    if signal == "grab_radial":
        return x * np.cos(phi) + y * np.sin(phi)
    return -x * np.sin(phi) + y * np.cos(phi)


def signal_components(
    columns: Mapping[str, Any],
    signals: Sequence[str] = DEFAULT_SIGNALS,
    *,
    segment: tuple[float, float] | None = None,
    segment_options: Mapping[str, Any] | None = None,
    **component_options,
) -> dict[str, list[Component]]:
    """Components of each signal of a log over one free-oscillation segment.

    ``columns``: the log's columns in SI with bare names (``time``,
    ``slew_angle``, ``slew_rate``, ..., see spec/machine-log.md).
    ``segment``: (t_start_s, t_end_s) to analyse; default the longest free
    segment (:func:`longest_free_segment` with ``segment_options``). Pass the
    recorded log's segment when analysing its simulated replay, so both are
    measured over the same window.
    ``component_options`` go to :func:`oscillation_components`.
    Optional signals whose columns are absent are left out of the result.
    """
    t = _time(columns)
    if segment is None:
        segment = longest_free_segment(columns, **dict(segment_options or {}))
    t0, t1 = (float(v) for v in segment)
    if not t1 > t0:
        raise SpectraInputError(f"segment ({t0}, {t1}) is empty")
    mask = (t >= t0) & (t <= t1)
    if mask.sum() < 16:
        raise SpectraInputError(
            f"segment ({t0:g}, {t1:g}) s holds {int(mask.sum())} samples of the log (need >= 16)"
        )
    if isinstance(signals, str):
        raise SpectraInputError(f"signals must be a sequence of names, got the string {signals!r}")
    out: dict[str, list[Component]] = {}
    for name in signals:
        values = signal_values(columns, name, mask)
        if values is None:
            continue
        out[name] = oscillation_components(t[mask], values, name=_SIGNAL_LABEL[name], **component_options)
    return out
