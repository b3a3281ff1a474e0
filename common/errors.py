"""Project exception types; every user-facing failure raises one of these with a clear message."""

from __future__ import annotations


class InstructioNetError(Exception):
    """Base class of all errors raised by this project."""


class UnknownShapeError(InstructioNetError, KeyError):
    """A shape name, class id or LDraw part number that the catalog does not hold."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else "unknown shape"


class UnknownColorError(InstructioNetError, KeyError):
    """An LDraw colour code that the colour table does not hold."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown colour"


class LDrawError(InstructioNetError, ValueError):
    """A malformed or unsupported LDraw file; names the file, line number and problem."""

    def __init__(self, source: str, line: int | None, problem: str) -> None:
        self.source = source
        self.line = line
        self.problem = problem
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {problem}")


class DatasetError(InstructioNetError, ValueError):
    """A missing, corrupt or inconsistent dataset file."""


class EnvUsageError(InstructioNetError, RuntimeError):
    """An env called out of order: step() before reset(), or after the episode terminated or truncated."""


class EnvOptionError(InstructioNetError, ValueError):
    """A reset option the env does not know, or one of the wrong type."""


class PolicyError(InstructioNetError, ValueError):
    """An unknown policy preset, an invalid policy config, or inputs the policy model cannot take."""


class WireError(InstructioNetError, ValueError):
    """A bus message that cannot be encoded or decoded; `reason` is one of `common.wire.codec.REASONS`."""

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {message}")


class BadRowError(InstructioNetError, ValueError):
    """A transition that cannot be trained on (`common.wire.validate`).

    Attributes:
        row: its index in the batch.
        field: the Transition field at fault ("image", "color", "click_mask", ...; "instruction" for its
            instruction image).
    """

    def __init__(self, row: int, field: str, message: str) -> None:
        self.row = row
        self.field = field
        super().__init__(message)


class EpisodeLogError(InstructioNetError, ValueError):
    """A missing, corrupt, truncated or foreign MCAP episode log, or an episode it does not hold."""
