"""Stage `ingest`: robot logs -> Parquet tables, one directory per log, and a manifest.

For each log, `out_dir/<log_id>/` holds `odometry.parquet`, `scans.parquet` (laser) or
`ranges.parquet` (sonar), and `mounts.parquet`; `out_dir/logs.parquet` has one row per
ingested source. `log_id` hashes the decoded content, so one recording gets one id in any
container; a source whose bytes (`source_digest`) are in the manifest with its tables
present is skipped. Tables stream in row groups and appear atomically: they are written
into a temporary directory beside them and renamed into place. The records come as
batches of Arrow columns (`LogReader.columns`); each batch is one row group, hashed as it
is written, so the tables and `log_id` are those a row at a time would give.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.errors import LogError
from pipeline.hashing import digest_strings, tree_digest
from pipeline.logs.reader import (
    LASER_SCAN,
    ODOMETRY,
    RANGE,
    LogMessage,
    LogReader,
    RecordColumns,
    StaticTransforms,
    Transform,
    TopicOverride,
    detect_container,
    open_log,
    resolve_mounts,
)
from pipeline.tables import make_table, read_table, table_schema, write_table

__all__ = ["MANIFEST", "IngestResult", "ingest_log", "ingest_logs", "log_tables"]

MANIFEST = "logs.parquet"
_BATCH_ROWS = {"odometry": 16384, "scans": 2048, "ranges": 16384}
"""Rows a batch and a row group: about 1 MB of odometry or sonar, 1.5 MB of a 181-beam laser."""
_PROGRESS_EVERY = 50_000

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


def log_tables(sensor: str) -> tuple[str, ...]:
    """The tables a log's directory holds, by its range sensor ("laser" or "sonar")."""
    return ("odometry", "scans" if sensor == "laser" else "ranges", "mounts")


class _TableStream:
    """One table of one log, written a row group a batch (`_BATCH_ROWS[name]` rows), hashed as written."""

    def __init__(self, name: str, path: Path) -> None:
        self.name = name
        self.rows = 0
        self._path = path
        self._schema = table_schema(name)
        self._hashes = {n: hashlib.sha256() for n in self._schema.names}
        self._writer: pq.ParquetWriter | None = None

    def write(self, arrays: Mapping[str, pa.Array]) -> None:
        """One batch of rows as a row group; arrays that are not columns of the table are ignored."""
        batch = pa.RecordBatch.from_arrays([arrays[n] for n in self._schema.names], schema=self._schema)
        for name, h in self._hashes.items():
            _hash_array(h, batch.column(name))
        if self._writer is None:
            self._writer = _parquet_writer(self._path, self._schema)
        self._writer.write_batch(batch, row_group_size=max(1, batch.num_rows))
        self.rows += batch.num_rows

    def close(self) -> str:
        """Finish the file; the table's content digest (independent of how it was batched)."""
        if self._writer is not None:
            self._writer.close()
        return digest_strings(f"{n}={h.hexdigest()}" for n, h in self._hashes.items())

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.close()


def _parquet_writer(path: Path, schema: pa.Schema) -> pq.ParquetWriter:
    """Fast to write and still compact: zstd level 1, dictionaries only for the strings
    (floats defeat them, and trying costs more than compressing), no min/max of lists."""
    return pq.ParquetWriter(
        path,
        schema,
        compression="zstd",
        compression_level=1,
        use_dictionary=[f.name for f in schema if pa.types.is_string(f.type)],
        write_statistics=[f.name for f in schema if not pa.types.is_list(f.type)],
    )


def _hash_array(h: Any, array: pa.Array) -> None:
    """Feed a column's values to a hash, the same however the rows are split into batches:
    fixed-width values as their bytes; a list or a string as its length (int64, in values
    or bytes) and then its values' bytes."""
    if pa.types.is_list(array.type):
        offsets = array.offsets.to_numpy()
        values = array.values.to_numpy(zero_copy_only=False)[offsets[0] : offsets[-1]]
        h.update(_length_prefixed(np.diff(offsets), values))
    elif pa.types.is_string(array.type):
        _, offsets_buffer, data = array.buffers()
        offsets = np.frombuffer(offsets_buffer, dtype=np.int32)[array.offset : array.offset + len(array) + 1]
        values = np.frombuffer(data, dtype=np.uint8)[offsets[0] : offsets[-1]] if data else np.zeros(0, np.uint8)
        h.update(_length_prefixed(np.diff(offsets), values))
    else:
        h.update(np.ascontiguousarray(array.to_numpy(zero_copy_only=False)))


def _length_prefixed(lengths: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The rows of a ragged column, each as its length (8 bytes, little-endian) and then its
    values' bytes, one after another. `lengths`: shape (rows,); `values`: shape (sum(lengths),)."""
    unit = np.dtype(f"u{values.dtype.itemsize}")
    head = 8 // unit.itemsize  # the length takes `head` units of the values' size
    words = lengths.astype("<i8").view(unit).reshape(-1, head)
    data = np.ascontiguousarray(values).view(unit)
    rows = len(lengths)
    if rows and np.all(lengths == lengths[0]):  # the usual case (a laser's beams): one block
        width = int(lengths[0])
        out = np.empty((rows, head + width), dtype=unit)
        out[:, :head] = words
        out[:, head:] = data.reshape(rows, width)
        return out
    out = np.empty(rows * head + len(data), dtype=unit)
    starts = np.zeros(rows, dtype=np.int64)
    np.cumsum(lengths[:-1] + head, out=starts[1:])
    out[(starts[:, None] + np.arange(head)).ravel()] = words.ravel()
    out[np.arange(len(data)) + np.repeat(np.arange(1, rows + 1) * head, lengths)] = data
    return out


@dataclass
class _Collected:
    """What a log's stream leaves besides its tables: transforms and the sensor frames seen."""

    transforms: list[Transform] = field(default_factory=list)
    frames: set[str] = field(default_factory=set)
    start_ns: int | None = None
    end_ns: int | None = None

    def saw(self, first_ns: int, last_ns: int) -> None:
        self.start_ns = first_ns if self.start_ns is None else min(self.start_ns, first_ns)
        self.end_ns = last_ns if self.end_ns is None else max(self.end_ns, last_ns)


_TABLE_OF_TYPE = {ODOMETRY: "odometry", LASER_SCAN: "scans", RANGE: "ranges"}


def _stream_tables(log: LogReader, tmp: Path, progress: ProgressCallback) -> tuple[dict[str, _TableStream], _Collected]:
    """Stream the log's records into its tables in `tmp`, a batch at a time; returns them (not yet closed)."""
    streams = {n: _TableStream(n, tmp / f"{n}.parquet") for n in log_tables(log.selection.sensor)[:2]}
    seen = _Collected()
    reported = 0
    try:
        for item in log.columns({t: _BATCH_ROWS[n] for t, n in _TABLE_OF_TYPE.items()}):
            _add(streams, seen, item)
            if log.messages_read // _PROGRESS_EVERY > reported:
                reported = log.messages_read // _PROGRESS_EVERY
                progress(f"{log.path}: {log.messages_read} messages")
    except BaseException:
        for stream in streams.values():
            stream.abort()
        raise
    return streams, seen


def _add(streams: Mapping[str, _TableStream], seen: _Collected, item: RecordColumns | LogMessage) -> None:
    """A batch of records into its table (its columns are named as the table's), or the
    transforms of a static transforms message."""
    if isinstance(item, LogMessage):
        seen.saw(item.t_ns, item.t_ns)
        if isinstance(item.record, StaticTransforms):
            seen.transforms.extend(item.record.transforms)
        return
    times = item.arrays["t_ns"]
    seen.saw(pc.min(times).as_py(), pc.max(times).as_py())
    table = _TABLE_OF_TYPE[item.msgtype]
    if table != "odometry":
        seen.frames.update(pc.unique(item.arrays["frame_id"]).to_pylist())
    streams[table].write(item.arrays)


def _mounts_table(seen: _Collected) -> tuple[pa.Table, list[str]]:
    mounts, warnings = resolve_mounts(seen.frames, seen.transforms)
    columns = {
        "frame_id": [m.frame_id for m in mounts],
        "x_m": [m.x_m for m in mounts],
        "y_m": [m.y_m for m in mounts],
        "yaw_rad": [m.yaw_rad for m in mounts],
        "source": [m.source for m in mounts],
    }
    return make_table("mounts", columns), warnings


def _check_rows(log: LogReader, streams: Mapping[str, _TableStream]) -> None:
    """A log whose topics exist but yield no message (cut before them) lacks what is needed."""
    if streams["odometry"].rows == 0:
        msg = f"{log.path}: no odometry: no {log.selection.odometry} message could be read"
        raise LogError(msg)
    if not any(s.rows for n, s in streams.items() if n != "odometry"):
        msg = f"{log.path}: no range data: no message on {', '.join(log.selection.range_topics)} could be read"
        raise LogError(msg)


def _install(tmp: Path, directory: Path) -> None:
    """Move each table from `tmp` into `directory`, one atomic rename each; the content hash
    names the directory, so a table already there has the same rows."""
    directory.mkdir(parents=True, exist_ok=True)
    for table in tmp.iterdir():
        os.replace(table, directory / table.name)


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
    with open_log(path, topics) as log:
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".ingest-", suffix=".tmp", dir=out_dir))
        try:
            result, manifest_row = _ingest_into(log, tmp, out_dir, digest, say)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    _write_manifest(out_dir, manifest_row)
    say(f"{path}: {result.log_id}: " + ", ".join(f"{n} {r} rows" for n, r in result.rows.items()))
    for warning in result.warnings:
        say(f"{path}: warning: {warning}")
    return result


def _ingest_into(
    log: LogReader, tmp: Path, out_dir: Path, digest: str, say: ProgressCallback
) -> tuple[IngestResult, dict[str, Any]]:
    streams, seen = _stream_tables(log, tmp, say)
    digests = {name: stream.close() for name, stream in streams.items()}
    _check_rows(log, streams)
    mounts, mount_warnings = _mounts_table(seen)
    write_table(mounts, tmp / "mounts.parquet")
    digests["mounts"] = digest_strings(_mount_strings(mounts))
    log_id = digest_strings(f"{n}={d}" for n, d in sorted(digests.items()))[:16]
    _install(tmp, out_dir / log_id)
    warnings = (*log.warnings, *mount_warnings)
    rows = {name: stream.rows for name, stream in streams.items()} | {"mounts": mounts.num_rows}
    result = IngestResult(log.path, log_id, out_dir / log_id, rows, truncated=log.truncated, warnings=warnings)
    manifest_row = {
        "log_id": log_id,
        "source_digest": digest,
        "path": str(log.path),
        "container": log.container,
        "odometry_topic": log.selection.odometry,
        "range_topics": ",".join(log.selection.range_topics),
        "sensor": log.selection.sensor,
        "messages": log.messages_read,
        "start_ns": seen.start_ns or 0,
        "end_ns": seen.end_ns or 0,
        "truncated": log.truncated,
        "warnings": "; ".join(w.replace("; ", ", ") for w in warnings),
    }
    return result, manifest_row


def _mount_strings(mounts: pa.Table) -> Iterable[str]:
    for m in mounts.to_pylist():
        yield f"{m['frame_id']}|{m['x_m']!r}|{m['y_m']!r}|{m['yaw_rad']!r}|{m['source']}"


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
