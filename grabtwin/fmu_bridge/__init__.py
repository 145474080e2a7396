"""Couple any FMI 2.0 / 3.0 co-simulation FMU to one twin actuator through a mapping file.

The bridge knows nothing about the physics backends: a backend hands it the
actuator coordinate, its rate and the valve command in SI and gets back the
effort (N.m or N) and the drive pressures (Pa, keyed by machine-log column).
"""

from .binding import BoundMapping, bind_mapping, resolve_parameters
from .coupling import CouplingOutput, FmuCoupling
from .errors import FmuError, FmuFileError, FmuMappingError
from .mapping import FmuMapping, ParameterMap, SignalMap, builtin_mapping_path, load_mapping, parse_mapping

__all__ = [
    "BoundMapping",
    "CouplingOutput",
    "FmuCoupling",
    "FmuError",
    "FmuFileError",
    "FmuMapping",
    "FmuMappingError",
    "ParameterMap",
    "SignalMap",
    "bind_mapping",
    "builtin_mapping_path",
    "load_mapping",
    "parse_mapping",
    "resolve_parameters",
]
