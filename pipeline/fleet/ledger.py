"""The fleet's ledger in the catalog: every log of a site by its content hash (`fleet_logs`:
new, ready, failed, empty or learned, and into which version) and every model version
(`fleet_versions`); one nightly run per catalog (a lock file beside it); and the crash
points at which the crash tests kill a run.

Every step is committed on its own: a log's row once its tables are written, a version
once its directory is in place; `record_version` is the one transaction that marks a
version's logs learned, so a run killed anywhere and started again finishes the work with
nothing lost and nothing counted twice.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import duckdb

from pipeline.errors import GrowbwError
from pipeline.hashing import tree_digest, tree_stat

__all__ = [
    "KILL_AT_ENV",
    "LEDGER_SCHEMA",
    "FleetLog",
    "catalog_lock",
    "crash_point",
    "last_version",
    "mark_empty",
    "new_logs",
    "night_logs",
    "pending_logs",
    "ready_nights",
    "record_prepared",
    "record_version",
    "register_logs",
]

LEDGER_SCHEMA = """
CREATE TABLE IF NOT EXISTS fleet_logs (
    site VARCHAR, source_digest VARCHAR, path VARCHAR, robot VARCHAR, night VARCHAR,
    status VARCHAR, log_id VARCHAR, reports VARCHAR, error VARCHAR, version INTEGER,
    stat VARCHAR,
    PRIMARY KEY (site, source_digest));
CREATE TABLE IF NOT EXISTS fleet_versions (
    site VARCHAR, version INTEGER, night VARCHAR, directory VARCHAR, logs INTEGER,
    robots INTEGER, steps BIGINT, states BIGINT, seconds DOUBLE,
    PRIMARY KEY (site, version));
"""

KILL_AT_ENV = "GROWBW_KILL_AT"
"""Fault injection for the crash tests: `GROWBW_KILL_AT=<point>` kills the run there."""


def crash_point(point: str) -> None:
    """A point a run may be killed at (`KILL_AT_ENV`): the crash tests' hook."""
    if os.environ.get(KILL_AT_ENV) == point:
        os.kill(os.getpid(), signal.SIGKILL)


@dataclass(frozen=True)
class FleetLog:
    """A log of the fleet: which robot, which night, where."""

    robot: str
    night: str
    path: Path


@contextlib.contextmanager
def catalog_lock(catalog: Path, wait: bool, progress: Callable[[str], None]) -> Iterator[None]:
    """One nightly run per catalog: a lock file beside it."""
    catalog.parent.mkdir(parents=True, exist_ok=True)
    path = catalog.with_name(catalog.name + ".nightly.lock")
    with path.open("a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            if not wait:
                raise GrowbwError(
                    f"{catalog}: another nightly run is working on this catalog ({holder}); "
                    "try again later, or pass --wait"
                ) from None
            progress(f"{catalog}: waiting for the nightly run of {holder}")
            fcntl.flock(f, fcntl.LOCK_EX)
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def register_logs(con: duckdb.DuckDBPyConnection, site: str, logs: Sequence[FleetLog]) -> int:
    """Record logs not seen before (by content); their count. A log whose path, sizes and
    times are as recorded is known without reading it."""
    seen = set(con.execute("SELECT path, stat FROM fleet_logs WHERE site = ?", [site]).fetchall())
    new = 0
    for log in logs:
        stat = tree_stat(log.path)
        if (str(log.path), stat) in seen:
            continue
        digest = tree_digest(log.path)
        known = con.execute("SELECT 1 FROM fleet_logs WHERE site = ? AND source_digest = ?", [site, digest]).fetchone()
        if known is None:
            con.execute(
                "INSERT INTO fleet_logs VALUES (?, ?, ?, ?, ?, 'new', NULL, NULL, NULL, NULL, ?)",
                [site, digest, str(log.path), log.robot, log.night, stat],
            )
            new += 1
    return new


def _scalar(con: duckdb.DuckDBPyConnection, sql: str, args: Sequence[Any]) -> Any:
    """The one value a query returns (None when it returns no row)."""
    row = con.execute(sql, args).fetchone()
    return None if row is None else row[0]


def pending_logs(con: duckdb.DuckDBPyConnection, site: str) -> int:
    """Logs still to prepare or to learn."""
    return int(_scalar(con, "SELECT count(*) FROM fleet_logs WHERE site = ? AND status IN ('new', 'ready')", [site]))


def new_logs(con: duckdb.DuckDBPyConnection, site: str) -> list[tuple[str, str]]:
    """(digest, path) of every log still to ingest and discretise, by night, robot, path."""
    return con.execute(
        "SELECT source_digest, path FROM fleet_logs WHERE site = ? AND status = 'new' ORDER BY night, robot, path", [site]
    ).fetchall()


def record_prepared(con: duckdb.DuckDBPyConnection, site: str, digest: str, outcome: dict[str, Any]) -> None:
    """A log prepared: `outcome` holds its status (ready or failed), log_id, reports, error."""
    con.execute(
        "UPDATE fleet_logs SET status = ?, log_id = ?, reports = ?, error = ? WHERE site = ? AND source_digest = ?",
        [outcome["status"], outcome["log_id"], outcome["reports"], outcome["error"], site, digest],
    )


def ready_nights(con: duckdb.DuckDBPyConnection, site: str) -> list[str]:
    """Nights with logs ready to learn, in order."""
    return [n for (n,) in con.execute(
        "SELECT DISTINCT night FROM fleet_logs WHERE site = ? AND status = 'ready' ORDER BY night", [site]).fetchall()]


def night_logs(con: duckdb.DuckDBPyConnection, site: str, night: str) -> list[tuple[str, str, str]]:
    """(robot, reports table, digest) of a night's ready logs."""
    return con.execute(
        "SELECT robot, reports, source_digest FROM fleet_logs WHERE site = ? AND status = 'ready' AND night = ? "
        "ORDER BY robot, path", [site, night]).fetchall()


def last_version(con: duckdb.DuckDBPyConnection, site: str) -> tuple[int, Path | None]:
    """The site's latest version number (0: none yet) and its directory."""
    last = _scalar(con, "SELECT max(version) FROM fleet_versions WHERE site = ?", [site]) or 0
    directory = _scalar(con, "SELECT directory FROM fleet_versions WHERE site = ? AND version = ?", [site, last])
    return last, Path(directory) if directory else None


def mark_empty(con: duckdb.DuckDBPyConnection, site: str, night: str) -> None:
    """A night whose ready logs hold no usable step."""
    con.execute("UPDATE fleet_logs SET status = 'empty' WHERE site = ? AND status = 'ready' AND night = ?", [site, night])


def record_version(
    con: duckdb.DuckDBPyConnection, site: str, version: int, night: str, directory: Path,
    digests: Sequence[str], robots: int, steps: int, states: int, seconds: float,
) -> None:
    """A version in place: its row, and its logs marked learned, in one transaction."""
    con.execute("BEGIN TRANSACTION")
    con.execute(
        "INSERT INTO fleet_versions VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [site, version, night, str(directory), len(digests), robots, steps, states, seconds])
    con.executemany(
        "UPDATE fleet_logs SET status = 'learned', version = ? WHERE site = ? AND source_digest = ?",
        [[version, site, d] for d in digests])
    con.execute("COMMIT")
