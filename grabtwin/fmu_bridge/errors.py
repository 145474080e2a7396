"""Errors of the FMU bridge."""

from __future__ import annotations

from pathlib import Path


class FmuMappingError(ValueError):
    """A mapping file is malformed, or does not fit the FMU it names.

    The message names the mapping file, the table and key, and the problem.
    """


class FmuError(RuntimeError):
    """The FMU itself failed: a bad archive, an unsupported kind, or a failing call.

    `log_messages` holds what the FMU reported through its logger (most recent
    last), because that is usually where a supplier's model says *why*.
    """

    def __init__(self, message: str, *, fmu_path: Path | str, log_messages: tuple[str, ...] = ()):
        self.fmu_path = Path(fmu_path)
        self.log_messages = tuple(log_messages)
        text = f"{self.fmu_path}: {message}"
        if self.log_messages:
            text += "\nFMU log:\n  " + "\n  ".join(self.log_messages)
        super().__init__(text)
