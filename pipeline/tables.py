"""Arrow schemas of every table (from `schemas/*.arrow.json`) and atomic Parquet I/O.

A table is written to a temporary file beside its destination and renamed over it, so a
reader sees the old file or the new one, never half of one. The same holds for an output
built as a directory (a ROS 2 bag): build it in `temporary_dir_beside(path)`, then
`atomic_replace` it over `path`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import TableError
from schemas import SCHEMA_DIR

__all__ = [
    "table_schema",
    "table_names",
    "make_table",
    "write_table",
    "read_table",
    "atomic_write_bytes",
    "atomic_write_text",
    "temporary_dir_beside",
    "atomic_replace",
    "release_arrow_memory",
]

_TYPES: dict[str, pa.DataType] = {
    "string": pa.string(),
    "int8": pa.int8(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "bool": pa.bool_(),
    "list<float32>": pa.list_(pa.float32()),
}


def table_names() -> list[str]:
    """Names of every table with a schema in `schemas/`."""
    return sorted(p.name.removesuffix(".arrow.json") for p in SCHEMA_DIR.glob("*.arrow.json"))


@cache
def table_schema(name: str) -> pa.Schema:
    """The Arrow schema of table `name`, with each field's description as metadata."""
    path = SCHEMA_DIR / f"{name}.arrow.json"
    doc = json.loads(path.read_text())
    fields = [
        pa.field(
            f["name"],
            _TYPES[f["type"]],
            nullable=f["nullable"],
            metadata={"description": f["description"]},
        )
        for f in doc["fields"]
    ]
    return pa.schema(fields, metadata={"table": name, "description": doc["description"]})


def make_table(name: str, columns: Mapping[str, Sequence[Any] | Any]) -> pa.Table:
    """Build table `name` from columns, cast to its schema; unknown or missing columns fail."""
    schema = table_schema(name)
    unknown = set(columns) - set(schema.names)
    if unknown:
        msg = f"table {name}: no such column(s) {', '.join(sorted(unknown))}"
        raise KeyError(msg)
    missing = [n for n in schema.names if n not in columns]
    if missing:
        msg = f"table {name}: missing column(s) {', '.join(missing)}"
        raise KeyError(msg)
    arrays = [pa.array(columns[f.name], type=f.type) for f in schema]
    return pa.Table.from_arrays(arrays, schema=schema)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()
"""What an ordinary new file gets (mkstemp's are private to their owner)."""


def _temporary_beside(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, _FILE_MODE)
    os.close(fd)
    return Path(tmp)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = _temporary_beside(path)
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def temporary_dir_beside(path: Path) -> Path:
    """A new empty directory `.<name>.*.tmp` beside `path`, on its file system so that what is
    built in it can be renamed over `path`; the caller removes it (`shutil.rmtree`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))


def atomic_replace(built: Path, path: Path, scratch: Path) -> None:
    """Move `built` (a file or a directory) to `path`, replacing whatever is there.

    A file over a file is one atomic rename. A directory, or a change of kind, moves the old
    one into `scratch` first (and back if the rename fails), so `path` is briefly absent but
    never half there. `scratch` is on `path`'s file system (`temporary_dir_beside(path)`),
    and the caller removes it with the old one inside.
    """
    if not path.exists() or (built.is_file() and path.is_file()):
        os.replace(built, path)
        return
    old = scratch / f"old-{path.name}"
    os.replace(path, old)
    try:
        os.replace(built, path)
    except OSError:
        os.replace(old, path)
        raise


def write_table(table: pa.Table, path: Path, row_group_size: int | None = None) -> Path:
    """Write a Parquet file atomically (temporary file, then rename)."""
    path = Path(path)
    tmp = _temporary_beside(path)
    try:
        pq.write_table(table, tmp, row_group_size=row_group_size, compression="zstd")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_table(name: str, path: Path) -> pa.Table:
    """Read a Parquet table and check it has table `name`'s columns (extra ones are kept;
    a nullable one it lacks reads as nulls: a table written before that column was
    added); a `TableError` naming the file if it cannot."""
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise TableError(f"{path}: no such file") from None
    except (OSError, pa.ArrowException) as err:
        raise TableError(f"{path}: not a readable {name} table ({' '.join(str(err).split())})") from err
    schema = table_schema(name)
    missing = [f for f in schema if f.name not in table.column_names]
    required = [f.name for f in missing if not f.nullable]
    if required:
        msg = f"{path}: not a {name} table: missing column(s) {', '.join(required)}"
        raise TableError(msg)
    for f in missing:
        table = table.append_column(f, pa.nulls(table.num_rows, f.type))
    return table


def release_arrow_memory() -> None:
    """Give the memory Arrow's pool and the C heap keep for reuse back to the system:
    after a stage that read or wrote a whole log, so that the next stage's peak does not
    sit on top of it (about 35 MB after ingesting a two-hour laser log, 50 MB after
    discretising it)."""
    pa.default_memory_pool().release_unused()
    libc = _glibc()
    if libc is not None:
        libc.malloc_trim(0)  # numpy's freed arrays, kept by glibc's heap otherwise


@cache
def _glibc() -> ctypes.CDLL | None:
    """The C library, where it is glibc (malloc_trim is glibc's); None elsewhere."""
    if sys.platform != "linux":
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return libc if hasattr(libc, "malloc_trim") else None
