"""Our own FMI 2.0 Co-Simulation FMUs of the hydraulic drives.

slew_drive/ and luff_drive/ hold the C source and modelDescription.xml of
each FMU, common/ the headers they share. No binary is shipped: build.build_fmu
compiles an FMU with gcc on first use into an explicit cache;
parameters.py turns a datasheet into the FMU parameter sets.
"""

from .build import FMU_NAMES, FmuBuildError, build_fmu, default_cache_dir
from .parameters import (
    cylinder_length_m,
    lever_arm_m,
    luff_parameters,
    slew_parameters,
    stroke_m,
    stroke_max_m,
)

__all__ = [
    "FMU_NAMES",
    "FmuBuildError",
    "build_fmu",
    "cylinder_length_m",
    "default_cache_dir",
    "lever_arm_m",
    "luff_parameters",
    "slew_parameters",
    "stroke_m",
    "stroke_max_m",
]
