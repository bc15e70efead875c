"""DuckDB over the project's Parquet tables: views named after the tables.

Two ways in: `connect_directory` makes an in-memory database with one view per table found
anywhere below a directory (one run, or a whole tree of runs); the catalog file
(`data/derived/growbw.duckdb` by default) keeps a list of registered directories and the
views of `schemas/views.sql` over all of them, so the plain `duckdb` client can query it too.
Views read the Parquet files where they lie: a new run of a registered directory shows up
without anything being copied. Both ways keep the keys of CONTRACT section 6: only complete
runs (`pipeline.results.rundir`) are read, each run_id once.

The catalog file is locked by whoever has it open (DuckDB allows one writing process, or
many readers). Opening it waits for the lock (`GROWBW_CATALOG_WAIT_S`, default 30 s) with a
message; a registration that still cannot get it is queued in `CATALOG.pending/` and done
by the next command that registers or queries, so no run is lost. Long jobs (`nightly`)
use `BriefConnection`, which holds the file only while a statement or transaction runs.
"""

from __future__ import annotations

import hashlib
import os
import re
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Self

import duckdb
import pyarrow as pa

from pipeline.errors import GrowbwError
from pipeline.results.rundir import RUN_TABLES, STAMP, FoundTables, find_tables
from pipeline.settings import DEFAULT_CATALOG
from pipeline.tables import atomic_write_text, table_names, table_schema
from schemas import SCHEMA_DIR

__all__ = [
    "DEFAULT_CATALOG",
    "CatalogBusy",
    "BriefConnection",
    "connect_directory",
    "query_directory",
    "register_runs",
    "queue_runs",
    "pending_runs",
    "connect_catalog",
    "format_relation",
    "resolve_catalog",
]

Say = Callable[[str], None]

WAIT_ENV = "GROWBW_CATALOG_WAIT_S"
DEFAULT_WAIT_S = 30.0


class CatalogBusy(GrowbwError):
    """Another process holds the catalog file longer than we were willing to wait."""


def resolve_catalog(path: Path | str) -> Path:
    """The catalog as an absolute path (a relative one is relative to the working directory:
    say which, so a second catalog never appears unnoticed)."""
    return Path(path).expanduser().resolve()


def _quote(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def _list_sql(paths: Iterable[Path | str]) -> str:
    return "[" + ", ".join(_quote(str(p)) for p in paths) + "]"


_SQL_TYPES = {
    pa.string(): "VARCHAR", pa.int8(): "TINYINT", pa.int32(): "INTEGER", pa.int64(): "BIGINT",
    pa.float32(): "FLOAT", pa.float64(): "DOUBLE", pa.bool_(): "BOOLEAN",
    pa.list_(pa.float32()): "FLOAT[]",
}


def _ident(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _empty_sql(name: str) -> str:
    """A typed empty row set with table `name`'s columns and `filename`."""
    cols = [f"NULL::{_SQL_TYPES[f.type]} AS {_ident(f.name)}" for f in table_schema(name)]
    return f"SELECT {', '.join(cols)}, NULL::VARCHAR AS filename WHERE false"


def _templates() -> tuple[str, dict[str, str], dict[str, str]]:
    """From schemas/views.sql: the complete-runs view, each template, and each table's template."""
    text = (SCHEMA_DIR / "views.sql").read_text()
    found = re.search(r"^-- view: growbw_complete_runs\n(?:--[^\n]*\n)*(.*?;)", text, flags=re.MULTILINE | re.DOTALL)
    if found is None:
        msg = f"{SCHEMA_DIR / 'views.sql'}: no growbw_complete_runs view"
        raise RuntimeError(msg)
    complete = found.group(1)
    templates, uses = {}, {}
    for kind, names, statement in re.findall(
        r"^-- template: (\w+)\n((?:--[^\n]*\n)*)(.*?;)", text, flags=re.MULTILINE | re.DOTALL
    ):
        templates[kind] = statement
        for line in names.splitlines():
            if not line.startswith("-- ("):
                for table in line.removeprefix("--").split():
                    uses[table] = kind
    return complete, templates, uses


def _view_statements(found: FoundTables, every_table: bool) -> list[str]:
    """The CREATE VIEW statements over what was found: the catalog's views (every table of
    views.sql), or for a directory also a plain view of any other table found."""
    complete, templates, uses = _templates()
    stamps = [d / STAMP for d in found.run_dirs]
    out = [complete.replace("{stamps}", _list_sql(stamps))]
    known = set(table_names())
    names = [t for t in uses if t in known]
    if every_table:
        names += sorted(t for t in found.other_files if t not in uses)
    for name in names:
        kind = uses.get(name, "plain")
        files = (found.run_files if name in RUN_TABLES else found.other_files).get(name, [])
        columns = ", ".join(f"t.{_ident(f.name)}" for f in table_schema(name))
        out.append(
            templates[kind].replace("{name}", name).replace("{columns}", columns)
            .replace("{files}", _list_sql(files)).replace("{empty}", _empty_sql(name))
        )
    return out


def incomplete_runs(directory: Path) -> list[Path]:
    """Directories below `directory` holding run tables but no stamp (left out of the views)."""
    return find_tables([Path(directory)]).incomplete


def connect_directory(directory: Path) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB with one view per table found anywhere below `directory`."""
    con = duckdb.connect()
    for statement in _view_statements(find_tables([Path(directory)]), every_table=True):
        con.execute(statement)
    return con


def format_relation(rel: duckdb.DuckDBPyRelation | None) -> str:
    """A query result as aligned text."""
    if rel is None:
        return ""
    columns = rel.columns
    cells = [[_cell(v) for v in row] for row in rel.fetchall()]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths)).rstrip()]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in cells]
    return "\n".join(lines)


def _run(con: duckdb.DuckDBPyConnection, sql: str, where: Path) -> str:
    try:
        return format_relation(con.sql(sql))
    except duckdb.Error as err:
        first = str(err).strip().splitlines()[0]
        raise GrowbwError(f"{where}: query failed: {first}") from err


def open_for_query(target: Path, say: Say | None = None) -> duckdb.DuckDBPyConnection:
    """A connection to query: a catalog file's (read-only, after registering what is
    queued), or an in-memory one over a directory's tables."""
    target = Path(target)
    if target.is_file():
        if target.suffix == ".parquet":
            raise GrowbwError(f"{target}: a table, not a run directory or a catalog; query its directory")
        if pending_runs(target):
            try:
                register_runs(target, [], say=say, wait_s=_wait_s() / 3)
            except CatalogBusy:
                pass  # still busy: the read below waits its turn like any reader
        return connect_catalog(target, read_only=True, say=say)
    return connect_directory(target)


def query_directory(directory: Path, sql: str, say: Say | None = None) -> str:
    """Run SQL over a directory's tables (or a catalog file's views), as aligned text."""
    with open_for_query(Path(directory), say) as con:
        return _run(con, sql, Path(directory))


def _wait_s() -> float:
    try:
        return float(os.environ.get(WAIT_ENV, DEFAULT_WAIT_S))
    except ValueError:
        raise GrowbwError(f"{WAIT_ENV}: {os.environ[WAIT_ENV]!r} is not a number of seconds") from None


def _busy(err: duckdb.Error) -> bool:
    return "Could not set lock" in str(err)


def connect_catalog(
    path: Path, read_only: bool = False, say: Say | None = None, wait_s: float | None = None
) -> duckdb.DuckDBPyConnection:
    """Open a catalog file, waiting up to `wait_s` for another process's lock (saying so
    once); one-line errors when it is not a catalog, or is still busy (`CatalogBusy`)."""
    wait_s = _wait_s() if wait_s is None else wait_s
    deadline, told = time.monotonic() + wait_s, False
    while True:
        try:
            return duckdb.connect(str(path), read_only=read_only)
        except duckdb.Error as err:
            first = str(err).strip().splitlines()[0]
            if not _busy(err):
                raise GrowbwError(f"{path}: cannot open the catalog: {first}") from err
            if time.monotonic() >= deadline:
                holder = re.search(r"held in (.*?)\. See", first)
                raise CatalogBusy(
                    f"{path}: the catalog is busy (held by {holder.group(1) if holder else 'another process'}) "
                    f"after waiting {wait_s:g} s"
                ) from err
            if not told and say is not None:
                say(f"{path}: waiting up to {wait_s:g} s for another process to release the catalog")
                told = True
            time.sleep(0.1)


class _Fetched:
    """A statement's rows, read before the connection closed."""

    def __init__(self, rows: list[tuple]) -> None:
        self._rows = rows

    def fetchall(self) -> list[tuple]:
        return list(self._rows)

    def fetchone(self) -> tuple | None:
        return self._rows[0] if self._rows else None


class BriefConnection:
    """A catalog connection for long jobs: the file is opened for each statement, or from
    BEGIN to COMMIT/ROLLBACK, and closed in between, so queries and registrations of other
    processes get their turn while the job computes. `execute` returns the rows fetched."""

    def __init__(self, path: Path, say: Say | None = None) -> None:
        self.path, self.say = Path(path), say
        self._held: duckdb.DuckDBPyConnection | None = None

    def _open(self) -> duckdb.DuckDBPyConnection:
        return connect_catalog(self.path, say=self.say)

    def _rows(self, con: duckdb.DuckDBPyConnection, sql: str, params: Any) -> list[tuple]:
        result = con.execute(sql, params) if params is not None else con.execute(sql)
        try:
            return result.fetchall()
        except duckdb.InvalidInputException:  # a statement without rows
            return []

    def execute(self, sql: str, params: Sequence[Any] | None = None) -> _Fetched:
        word = sql.strip().split(None, 1)[0].upper() if sql.strip() else ""
        if word == "BEGIN":
            self._held = self._open()
        if self._held is not None:
            rows = self._rows(self._held, sql, params)
            if word in ("COMMIT", "ROLLBACK", "END", "ABORT"):
                self._held.close()
                self._held = None
            return _Fetched(rows)
        with self._open() as con:
            return _Fetched(self._rows(con, sql, params))

    def executemany(self, sql: str, params: Sequence[Sequence[Any]]) -> None:
        if self._held is not None:
            self._held.executemany(sql, params)
            return
        with self._open() as con:
            con.executemany(sql, params)

    def close(self) -> None:
        if self._held is not None:
            self._held.close()  # an open transaction is rolled back
            self._held = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _queue_dir(catalog: Path) -> Path:
    return catalog.with_name(catalog.name + ".pending")


def queue_runs(catalog: Path, run_dirs: Iterable[Path]) -> Path:
    """Remember run directories to register when the catalog is free: one small file each
    in `CATALOG.pending/`, read by the next `register_runs` or catalog query."""
    queue = _queue_dir(Path(catalog))
    queue.mkdir(parents=True, exist_ok=True)
    for run_dir in run_dirs:
        text = str(Path(run_dir).resolve())
        atomic_write_text(queue / f"{hashlib.sha256(text.encode()).hexdigest()[:16]}.run", text + "\n")
    return queue


def pending_runs(catalog: Path) -> dict[Path, Path]:
    """The queued run directories, by their queue file."""
    queue = _queue_dir(Path(catalog))
    if not queue.is_dir():
        return {}
    out = {}
    for entry in sorted(queue.glob("*.run")):
        try:
            out[entry] = Path(entry.read_text().strip())
        except FileNotFoundError:  # registered by another process meanwhile
            continue
    return out


def _outermost(roots: Iterable[Path]) -> list[Path]:
    """The roots not inside another (whose walks would find their files again)."""
    roots = sorted(set(roots))
    return [r for r in roots if not any(o != r and r.is_relative_to(o) for o in roots)]


def register_runs(
    catalog: Path, run_dirs: Iterable[Path], say: Say | None = None, wait_s: float | None = None
) -> list[str]:
    """Add run directories (and any queued ones) to the catalog and (re)make its views over
    every registered directory; the views made. `CatalogBusy` when the catalog stayed locked
    (the caller queues the runs: `queue_runs`)."""
    catalog = Path(catalog)
    catalog.parent.mkdir(parents=True, exist_ok=True)
    queued = pending_runs(catalog)
    new = [Path(d).resolve() for d in run_dirs] + list(queued.values())
    with connect_catalog(catalog, say=say, wait_s=wait_s) as con:
        con.execute("CREATE TABLE IF NOT EXISTS growbw_runs (run_dir VARCHAR PRIMARY KEY)")
        for run_dir in new:
            con.execute("INSERT OR IGNORE INTO growbw_runs VALUES (?)", [str(run_dir)])
        roots = _outermost(Path(r) for (r,) in con.execute("SELECT run_dir FROM growbw_runs").fetchall())
        con.execute("BEGIN TRANSACTION")
        made = []
        for statement in _view_statements(find_tables(roots), every_table=False):
            con.execute(statement)
            view = re.search(r'VIEW "?(\w+)"?', statement)
            made.append(view.group(1) if view else statement)
        con.execute("COMMIT")
    for entry in queued:
        entry.unlink(missing_ok=True)
    return made


def _cell(value: object) -> str:
    if value is None:
        return "NULL"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
