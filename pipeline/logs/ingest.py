"""Ingest's library part: a log's records into its Parquet tables, hashed as they are written.

`write_log_tables` streams an open log (`pipeline.logs.reader.LogReader.columns`) into
`odometry.parquet`, `scans.parquet` or `ranges.parquet`, and `mounts.parquet`, in a directory
the caller gives (the stage `stages.ingest` writes into a temporary one and renames it into
place). Each batch of records is one row group and is hashed as it is written, a column at a
time over its whole buffers, so that the tables' digests (and the `log_id` made of them) do
not depend on how the rows were batched.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.errors import LogError
from pipeline.hashing import digest_strings
from pipeline.logs.convert import RecordColumns
from pipeline.logs.reader import LogReader, resolve_mounts
from pipeline.logs.types import (
    LASER_SCAN,
    ODOMETRY,
    RANGE,
    LogMessage,
    StaticTransforms,
    Transform,
)
from pipeline.tables import make_table, table_schema, write_table

__all__ = ["LogTables", "hash_array", "log_id_of", "log_tables", "write_log_tables"]

_BATCH_ROWS = {"odometry": 16384, "scans": 2048, "ranges": 16384}
"""Rows a batch and a row group: about 1 MB of odometry or sonar, 1.5 MB of a 181-beam laser."""
_BATCH_VALUES = 1 << 20
"""Beams a batch and a row group at most (4 MB): wide scans come in fewer rows, so memory
follows the log's bytes, not its message count."""
_PROGRESS_EVERY = 50_000

ProgressCallback = Callable[[str], None]


class TableStream:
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
            hash_array(h, batch.column(name))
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


def hash_array(h: Any, array: pa.Array) -> None:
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


def _stream_tables(
    log: LogReader, tmp: Path, progress: ProgressCallback, bulk: bool = True
) -> tuple[dict[str, TableStream], _Collected]:
    """Stream the log's records into its tables in `tmp`, a batch at a time; returns them (not yet closed)."""
    streams = {n: TableStream(n, tmp / f"{n}.parquet") for n in log_tables(log.selection.sensor)[:2]}
    seen = _Collected()
    reported = 0
    try:
        for item in log.columns({t: _BATCH_ROWS[n] for t, n in _TABLE_OF_TYPE.items()}, _BATCH_VALUES, bulk=bulk):
            _add(streams, seen, item)
            if log.messages_read // _PROGRESS_EVERY > reported:
                reported = log.messages_read // _PROGRESS_EVERY
                progress(f"{log.path}: {log.messages_read} messages")
    except BaseException:
        for stream in streams.values():
            stream.abort()
        raise
    return streams, seen


def _add(streams: Mapping[str, TableStream], seen: _Collected, item: RecordColumns | LogMessage) -> None:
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


def _check_rows(log: LogReader, streams: Mapping[str, TableStream]) -> None:
    """A log whose topics exist but yield no message (cut before them) lacks what is needed."""
    if streams["odometry"].rows == 0:
        msg = f"{log.path}: no odometry: no {log.selection.odometry} message could be read"
        raise LogError(msg)
    if not any(s.rows for n, s in streams.items() if n != "odometry"):
        msg = f"{log.path}: no range data: no message on {', '.join(log.selection.range_topics)} could be read"
        raise LogError(msg)

def log_tables(sensor: str) -> tuple[str, ...]:
    """The tables a log's directory holds, by its range sensor ("laser" or "sonar")."""
    return ("odometry", "scans" if sensor == "laser" else "ranges", "mounts")


@dataclass(frozen=True)
class LogTables:
    """What `write_log_tables` wrote: rows and content digest per table, the log's time
    span and the warnings about its mounts."""

    rows: dict[str, int]
    digests: dict[str, str]
    start_ns: int
    end_ns: int
    mount_warnings: tuple[str, ...]

    @property
    def log_id(self) -> str:
        return log_id_of(self.digests)


def log_id_of(digests: Mapping[str, str]) -> str:
    """A log's id: its tables' content digests, hashed (16 hex digits)."""
    return digest_strings(f"{n}={d}" for n, d in sorted(digests.items()))[:16]


def write_log_tables(
    log: LogReader, directory: Path, progress: ProgressCallback | None = None, *, bulk: bool = True
) -> LogTables:
    """Stream the log's tables into `directory` (which exists); LogError if it lacks
    odometry or range data once read. `bulk=False` reads even a plain MCAP message by
    message (`LogReader.columns`), as the bulk path's tests compare."""
    streams, seen = _stream_tables(log, directory, progress or (lambda _: None), bulk)
    digests = {name: stream.close() for name, stream in streams.items()}
    _check_rows(log, streams)
    mounts, mount_warnings = _mounts_table(seen)
    write_table(mounts, directory / "mounts.parquet")
    digests["mounts"] = digest_strings(_mount_strings(mounts))
    rows = {name: stream.rows for name, stream in streams.items()} | {"mounts": mounts.num_rows}
    return LogTables(rows, digests, seen.start_ns or 0, seen.end_ns or 0, tuple(mount_warnings))


def _mount_strings(mounts: pa.Table) -> Iterable[str]:
    for m in mounts.to_pylist():
        yield f"{m['frame_id']}|{m['x_m']!r}|{m['y_m']!r}|{m['yaw_rad']!r}|{m['source']}"
