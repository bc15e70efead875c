"""What makes a directory a run: its stamp, and the tables that belong to it.

A learning run (or a fleet version) writes its tables first and its stamp last: a file
`run_id` holding the run's identity. A directory without a stamp, or whose stamp names
another run than its tables, is not a run to any reader (an interrupted learn, a half
re-learn): the catalog's views, `growbw query`, `evaluate` and `plot` all leave it out
or refuse it. Hidden entries and temporaries (`.NAME.*.tmp` files of an atomic write,
`logs/.ingest-*.tmp/` directories of a killed ingest) are never read.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import GrowbwError
from pipeline.tables import atomic_write_text, table_names

__all__ = [
    "STAMP",
    "RUN_TABLES",
    "write_stamp",
    "read_stamp",
    "require_run",
    "FoundTables",
    "find_tables",
]

STAMP = "run_id"
"""Written last into a run's directory: the run whose every output is in place."""

RUN_TABLES = frozenset({
    "runs", "corridors", "corridor_lengths", "sensor_model", "actuator_model", "rounds", "usage",
    "posteriors", "metrics", "map_issues", "robot_sensor_model", "robot_actuator_model",
    "fleet_health",
})
"""Tables that lie in a run's directory and carry its run_id: read only from complete runs."""


def write_stamp(run_dir: Path, run_id: str) -> Path:
    """Mark `run_dir` complete: call after every table of the run is in place."""
    path = Path(run_dir) / STAMP
    atomic_write_text(path, run_id + "\n")
    return path


def read_stamp(run_dir: Path) -> str | None:
    """The run_id a directory's stamp names, or None when it has none."""
    try:
        return (Path(run_dir) / STAMP).read_text().strip() or None
    except (FileNotFoundError, NotADirectoryError):
        return None


def require_run(run_dir: Path) -> str:
    """The run_id of a complete run directory; a one-line error for anything else."""
    run_id = read_stamp(run_dir)
    if run_id is None:
        raise GrowbwError(
            f"{run_dir}: not a complete run: no {STAMP} stamp (not learned here, or a learn was "
            "interrupted: run growbw learn again)"
        )
    return run_id


def _hidden(name: str) -> bool:
    return name.startswith(".") or name.endswith(".tmp")


def _walk(root: Path) -> Iterator[tuple[Path, list[str]]]:
    """Every directory below `root` (itself included) and its files, hidden entries and
    temporaries left out, in a fixed order."""
    for here, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not _hidden(d))
        yield Path(here), sorted(f for f in files if not _hidden(f))


@dataclass
class FoundTables:
    """The Parquet files below some roots, by table."""

    run_files: dict[str, list[Path]] = field(default_factory=dict)
    """Tables of RUN_TABLES, wherever they lie (the views keep those of complete runs)."""
    other_files: dict[str, list[Path]] = field(default_factory=dict)
    """Every other table: the logs' (`logs`, `reports`, ...), `localization`."""
    run_dirs: list[Path] = field(default_factory=list)
    """Directories holding run tables: where a stamp is looked for."""
    incomplete: list[Path] = field(default_factory=list)
    """Those of them without a stamp (today)."""


def find_tables(roots: list[Path]) -> FoundTables:
    """The tables below each root (`corridors.parquet`, and `LOG.route.parquet` for a log's
    side tables), each file once however the roots nest."""
    known, found, seen = set(table_names()), FoundTables(), set()
    for root in roots:
        if not Path(root).is_dir():
            continue
        for here, files in _walk(Path(root).resolve()):
            if here in seen:
                continue
            seen.add(here)
            holds_run = False
            for name in files:
                if not name.endswith(".parquet"):
                    continue
                table = name.removesuffix(".parquet").rsplit(".", 1)[-1]
                if table in RUN_TABLES:
                    found.run_files.setdefault(table, []).append(here / name)
                    holds_run = True
                elif table in known:
                    found.other_files.setdefault(table, []).append(here / name)
            if holds_run:
                found.run_dirs.append(here)
                if STAMP not in files:
                    found.incomplete.append(here)
    return found
