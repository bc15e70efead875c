"""The project's schemas as files: the map's JSON Schema and one Arrow schema per table."""

from __future__ import annotations

from pathlib import Path

SCHEMA_DIR = Path(__file__).resolve().parent

__all__ = ["SCHEMA_DIR"]
