"""Errors of the FMU bridge.

Two kinds, as the command line tells them apart: `FmuMappingError` (a
ValueError) is bad input the user fixes in a mapping file (exit 2);
`FmuError` is a run that failed in or around the FMU (exit 1). An FMU file
that the mapping names but that is not there is both (`FmuFileError`): the
mapping is wrong, and the error still carries the FMU's path.
"""

from __future__ import annotations

from pathlib import Path

# FMI status labels, by value (fmi2Status and fmi3Status alike).
STATUS_LABELS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_WARNING, _ERROR = 1, 3
# How many of the FMU's own error messages the first line of an FmuError quotes.
_REASONS_QUOTED = 3


def status_label(status: int) -> str:
    return STATUS_LABELS[status] if 0 <= status < len(STATUS_LABELS) else f"illegal status {status}"


class FmuMappingError(ValueError):
    """A mapping file is malformed, or does not fit the FMU it names.

    The message names the mapping file, the table and key, and the problem.
    """


class FmuError(RuntimeError):
    """The FMU itself failed: a bad archive, an unsupported kind, or a failing call.

    `log_messages` holds what the FMU reported through its logger (most recent
    last), because that is usually where a supplier's model says *why*. The
    first line of the message quotes the FMU's own reason (its most recent
    Error or Fatal messages, else its warnings) when it logged one, so that a
    one-line report still says why; the whole log follows on further lines.
    """

    def __init__(
        self,
        message: str,
        *,
        fmu_path: Path | str,
        log_messages: tuple[str, ...] = (),
        log_statuses: tuple[int, ...] = (),
    ):
        self.fmu_path = Path(fmu_path)
        self.log_messages = tuple(log_messages)
        self.reason = fmu_reason(self.log_messages, tuple(log_statuses))
        text = f"{self.fmu_path}: {message}"
        if self.reason:
            text += f"; the FMU says: {self.reason}"
        if self.log_messages:
            text += "\nFMU log:\n  " + "\n  ".join(self.log_messages)
        super().__init__(text)


class FmuFileError(FmuError, FmuMappingError):
    """The FMU file a mapping names does not exist: bad input (a ValueError,
    exit 2 on the command line) that also carries the FMU's path like an FmuError."""


def fmu_reason(messages: tuple[str, ...], statuses: tuple[int, ...]) -> str:
    """The FMU's own account of a failure, on one line: its most recent
    messages logged as Error or Fatal (else as Warning), oldest first."""
    if len(statuses) != len(messages):
        return ""
    for floor in (_ERROR, _WARNING):
        picked = [m for m, s in zip(messages, statuses) if s >= floor]
        if picked:
            tail = list(dict.fromkeys(_one_line(m) for m in picked[-_REASONS_QUOTED:]))
            return " | ".join(t for t in tail if t)
    return ""


def _one_line(message: str) -> str:
    """A logged message without its "[status] category: " prefix, on one line
    (a Python traceback keeps its last line, the exception itself)."""
    text = message
    if text.startswith("["):
        _, _, rest = text.partition("] ")
        category, sep, body = rest.partition(": ")
        text = body if sep and " " not in category else rest
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    if not lines:
        return ""
    if lines[0].startswith("Traceback"):
        return lines[-1]
    return " ".join(lines)
