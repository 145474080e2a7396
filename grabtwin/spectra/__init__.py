"""Oscillation components of logged and simulated signals (frequency, damping).

Public API:

* :func:`free_oscillation_segments` -- where the joints rest and the grab swings freely.
* :func:`oscillation_components` -- high-resolution (TLS-ESPRIT) damped components.
* :func:`spectrum` -- zero-padded windowed amplitude spectrum for plots.
* :func:`signal_components` -- all of the above for a log's columns.
"""

from .components import Component, oscillation_components
from .preprocess import DropoutWarning, SpectraInputError
from .segments import free_oscillation_segments
from .signals import (
    DEFAULT_SIGNALS,
    KNOWN_SIGNALS,
    free_segments,
    longest_free_segment,
    signal_components,
)
from .spectrum import spectrum

__all__ = [
    "DEFAULT_SIGNALS",
    "KNOWN_SIGNALS",
    "Component",
    "DropoutWarning",
    "SpectraInputError",
    "free_oscillation_segments",
    "free_segments",
    "longest_free_segment",
    "oscillation_components",
    "signal_components",
    "spectrum",
]
