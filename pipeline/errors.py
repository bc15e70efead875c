"""One exception hierarchy: the CLI turns any `GrowbwError` into one line on stderr, exit 2."""

from __future__ import annotations

__all__ = [
    "GrowbwError",
    "MapError",
    "LogError",
    "ModelError",
    "UnexplainedStep",
    "TruthError",
    "ReportsError",
    "TableError",
]


class GrowbwError(Exception):
    """Base of every error a user can cause; its message is one line naming the file."""


class MapError(GrowbwError):
    """A topological map is malformed or inconsistent."""


class TruthError(GrowbwError):
    """A ground-truth file is malformed or does not match its map."""


class LogError(GrowbwError):
    """A robot log cannot be read or lacks what learning needs."""


class ReportsError(GrowbwError):
    """A reports table (action and feature reports) is malformed."""


class TableError(GrowbwError, ValueError):
    """A Parquet table cannot be read or lacks its schema's columns."""


class ModelError(GrowbwError):
    """The model cannot explain the data or was given inconsistent parameters."""


class UnexplainedStep(ModelError):
    """No state of the model is consistent with a trace up to `step`."""

    def __init__(self, message: str, step: int) -> None:
        super().__init__(message)
        self.step = step
