"""Stage `ingest`: robot logs -> Parquet tables, one directory per log, and a manifest.

For each log, `out_dir/<log_id>/` holds `odometry.parquet`, `scans.parquet` (laser) or
`ranges.parquet` (sonar), and `mounts.parquet`; `out_dir/logs.parquet` has one row per
ingested source. `log_id` hashes the decoded content, so one recording gets one id in any
container; a source whose bytes (`source_digest`) are in the manifest with its tables
present is skipped. Tables appear atomically: they are written (`pipeline.logs.ingest`)
into a temporary directory `.ingest-*.tmp` beside them, locked while in use, and renamed
into place; what a killed run left behind (an unlocked temporary) the next run removes.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from pipeline.errors import LogError
from pipeline.hashing import tree_digest
from pipeline.logs.ingest import log_tables, write_log_tables
from pipeline.logs.reader import LogReader, TopicOverride, detect_container, open_log
from pipeline.tables import make_table, read_table, table_schema, write_table

__all__ = ["MANIFEST", "IngestResult", "ingest_log", "ingest_logs", "log_tables", "remove_leftovers"]

MANIFEST = "logs.parquet"
ProgressCallback = Callable[[str], None]


@dataclass(frozen=True)
class IngestResult:
    """What became of one log: its id and directory, or the one-line error that stopped it."""

    path: Path
    log_id: str | None = None
    directory: Path | None = None
    rows: Mapping[str, int] = field(default_factory=dict)
    skipped: bool = False
    truncated: bool = False
    warnings: tuple[str, ...] = ()
    error: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the log's tables are in place (ingested now or before)."""
        return self.error is None


def _install(tmp: Path, directory: Path) -> None:
    """Move each table from `tmp` into `directory`, one atomic rename each; the content hash
    names the directory, so a table already there has the same rows."""
    directory.mkdir(parents=True, exist_ok=True)
    for table in tmp.glob("*.parquet"):
        os.replace(table, directory / table.name)


_TMP_PREFIX, _TMP_SUFFIX, _TMP_LOCK = ".ingest-", ".tmp", ".in-use"
_STALE_FILE_S = 600.0
"""A manifest's temporary file older than this was left by a killed write (a write takes a second)."""


@contextlib.contextmanager
def _work_dir(out_dir: Path) -> Iterator[Path]:
    """A new temporary directory in `out_dir`, locked (flock on a file in it) while in use,
    removed after; leftovers of killed runs are removed first."""
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_leftovers(out_dir)
    tmp = Path(tempfile.mkdtemp(prefix=_TMP_PREFIX, suffix=_TMP_SUFFIX, dir=out_dir))
    try:
        with (tmp / _TMP_LOCK).open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def remove_leftovers(out_dir: Path) -> list[Path]:
    """Remove what killed runs left in `out_dir`: temporaries of ingest no live process
    holds, and stale temporary files of the manifest; returns what was removed."""
    removed = []
    for tmp in out_dir.glob(f"{_TMP_PREFIX}*{_TMP_SUFFIX}"):
        if tmp.is_dir() and not _in_use(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
            removed.append(tmp)
    for tmp in out_dir.glob(f".{MANIFEST}.*.tmp"):
        with contextlib.suppress(OSError):
            if time.time() - tmp.stat().st_mtime > _STALE_FILE_S:
                tmp.unlink()
                removed.append(tmp)
    return removed


def _in_use(tmp: Path) -> bool:
    """Whether a live process holds the temporary's lock (a new one, not locked yet, counts)."""
    try:
        with (tmp / _TMP_LOCK).open("r") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except FileNotFoundError:  # made, not locked yet, or left before its lock was made
        with contextlib.suppress(OSError):
            return time.time() - tmp.stat().st_mtime < _STALE_FILE_S
        return False
    except BlockingIOError:
        return True
    except OSError:
        return True  # cannot tell: leave it
    return False


def _read_manifest(out_dir: Path) -> list[dict[str, Any]]:
    path = out_dir / MANIFEST
    if not path.exists():
        return []
    try:
        return read_table("logs", path).select(table_schema("logs").names).to_pylist()
    except (OSError, ValueError, pa.ArrowException) as err:
        msg = f"{path}: not a readable logs table ({' '.join(str(err).split())})"
        raise LogError(msg) from err


def _write_manifest(out_dir: Path, row: Mapping[str, Any]) -> None:
    """Merge one row into the manifest: it replaces rows of the same path or source digest."""
    rows = [
        r
        for r in _read_manifest(out_dir)
        if r["path"] != row["path"] and r["source_digest"] != row["source_digest"]
    ]
    rows = sorted([*rows, dict(row)], key=lambda r: (r["path"], r["source_digest"]))
    columns = {name: [r[name] for r in rows] for name in table_schema("logs").names}
    write_table(make_table("logs", columns), out_dir / MANIFEST)


def _unchanged(out_dir: Path, digest: str, topics: TopicOverride | None) -> dict[str, Any] | None:
    """The manifest row of a source already ingested with these topics, if its tables exist."""
    for row in _read_manifest(out_dir):
        if row["source_digest"] != digest or not _same_topics(row, topics):
            continue
        directory = out_dir / row["log_id"]
        if all((directory / f"{n}.parquet").exists() for n in log_tables(row["sensor"])):
            return row
    return None


def _same_topics(row: Mapping[str, Any], topics: TopicOverride | None) -> bool:
    if not topics:
        return True
    if "odometry" in topics and topics["odometry"] != row["odometry_topic"]:
        return False
    wanted = topics.get("range")
    if wanted is None:
        return True
    names = [wanted] if isinstance(wanted, str) else list(wanted)
    return ",".join(names) == row["range_topics"]


def _source_digest(path: Path) -> str:
    try:
        return tree_digest(path)
    except FileNotFoundError as err:
        msg = f"{path}: no such file or directory"
        raise LogError(msg) from err
    except OSError as err:
        msg = f"{path}: cannot read: {err.strerror}"
        raise LogError(msg) from err


def _skipped(path: Path, out_dir: Path, row: Mapping[str, Any]) -> IngestResult:
    warnings = tuple(w for w in str(row["warnings"]).split("; ") if w)
    return IngestResult(
        path, row["log_id"], out_dir / row["log_id"], skipped=True, truncated=bool(row["truncated"]), warnings=warnings
    )


def ingest_log(
    path: Path | str,
    out_dir: Path | str,
    topics: TopicOverride | None = None,
    progress: ProgressCallback | None = None,
) -> IngestResult:
    """Decode one log into `out_dir/<log_id>/` and record it in the manifest.

    Raises LogError (one line naming the file) if it is not a log or lacks odometry or
    range data; a truncated log is ingested up to its cut, with `truncated` set.
    """
    path, out_dir = Path(path), Path(out_dir)
    say = progress or (lambda _: None)
    detect_container(path)  # fail fast, before hashing what may not be a log
    digest = _source_digest(path)
    row = _unchanged(out_dir, digest, topics)
    if row is not None:
        say(f"{path}: unchanged, already ingested as {row['log_id']}")
        return _skipped(path, out_dir, row)
    say(f"{path}: reading")
    with open_log(path, topics) as log, _work_dir(out_dir) as tmp:
        result, manifest_row = _ingest_into(log, tmp, out_dir, digest, say)
    _write_manifest(out_dir, manifest_row)
    say(f"{path}: {result.log_id}: " + ", ".join(f"{n} {r} rows" for n, r in result.rows.items()))
    for warning in result.warnings:
        say(f"{path}: warning: {warning}")
    return result


def _ingest_into(
    log: LogReader, tmp: Path, out_dir: Path, digest: str, say: ProgressCallback
) -> tuple[IngestResult, dict[str, Any]]:
    tables = write_log_tables(log, tmp, say)
    log_id = tables.log_id
    _install(tmp, out_dir / log_id)
    warnings = (*log.warnings, *tables.mount_warnings)
    result = IngestResult(log.path, log_id, out_dir / log_id, tables.rows, truncated=log.truncated, warnings=warnings)
    manifest_row = {
        "log_id": log_id,
        "source_digest": digest,
        "path": str(log.path),
        "container": log.container,
        "odometry_topic": log.selection.odometry,
        "range_topics": ",".join(log.selection.range_topics),
        "sensor": log.selection.sensor,
        "messages": log.messages_read,
        "start_ns": tables.start_ns,
        "end_ns": tables.end_ns,
        "truncated": log.truncated,
        "warnings": "; ".join(w.replace("; ", ", ") for w in warnings),
    }
    return result, manifest_row


def ingest_logs(
    paths: Iterable[Path | str],
    out_dir: Path | str,
    topics: TopicOverride | None = None,
    progress: ProgressCallback | None = None,
    *,
    keep_going: bool = True,
) -> list[IngestResult]:
    """Ingest several logs; with `keep_going`, a log that fails is marked failed (its
    `error` is the one-line message) and the others go on, else the first LogError is raised."""
    results: list[IngestResult] = []
    for path in paths:
        try:
            results.append(ingest_log(path, out_dir, topics, progress))
        except LogError as err:
            if not keep_going:
                raise
            if progress is not None:
                progress(f"failed: {err}")
            results.append(IngestResult(Path(path), error=str(err)))
    return results
