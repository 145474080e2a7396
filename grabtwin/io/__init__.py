"""Readers and writers for grabtwin's input contracts (spec/datasheet.md, spec/machine-log.md)."""

from grabtwin.io.datasheet import (
    Boom,
    Cable,
    Datasheet,
    DatasheetError,
    Grab,
    LuffDrive,
    MachineInfo,
    SlewDrive,
    UpperCarriage,
    flat_values,
    load_datasheet,
    parse_datasheet,
    save_datasheet,
    with_values,
)
from grabtwin.io.machine_log import (
    LogDropoutWarning,
    LogError,
    LogGap,
    MachineLog,
    find_gaps,
    read_log,
    write_log,
)

__all__ = [
    "Boom", "Cable", "Datasheet", "DatasheetError", "Grab", "LuffDrive", "MachineInfo",
    "SlewDrive", "UpperCarriage", "flat_values", "load_datasheet", "parse_datasheet",
    "save_datasheet", "with_values",
    "LogDropoutWarning", "LogError", "LogGap", "MachineLog", "find_gaps", "read_log", "write_log",
]
