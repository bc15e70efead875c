"""DuckDB over the project's Parquet tables: views named after the tables.

Two ways in: `query_directory` makes an in-memory database with one view per table found
anywhere below a directory (one run, or a whole tree of runs); the catalog file
(`data/derived/growbw.duckdb` by default) keeps a list of registered runs and the views of
`schemas/views.sql` over all of them, so the plain `duckdb` client can query it too.
Views read the Parquet files where they lie: a new run of a registered directory shows up
without anything being copied.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

import duckdb

from pipeline.errors import GrowbwError
from pipeline.settings import DEFAULT_CATALOG
from pipeline.tables import table_names
from schemas import SCHEMA_DIR

__all__ = [
    "DEFAULT_CATALOG",
    "connect_directory",
    "query_directory",
    "register_runs",
    "connect_catalog",
    "format_relation",
]

def _quote(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def _files_sql(paths: Iterable[str]) -> str:
    return "[" + ", ".join(_quote(p) for p in paths) + "]"


def _view_statements() -> dict[str, str]:
    """The CREATE VIEW statement of every view in schemas/views.sql, by view name."""
    text = (SCHEMA_DIR / "views.sql").read_text()
    return {
        name: statement.strip()
        for name, statement in re.findall(r"^-- view: (\w+)\n(.*?;)", text, flags=re.M | re.S)
    }


def _table_files(root: Path) -> dict[str, list[Path]]:
    """The Parquet files below `root` by table (`corridors.parquet`, and `LOG.route.parquet`
    for a log's side tables), in one walk."""
    known, out = set(table_names()), {}
    for path in sorted(root.rglob("*.parquet")):
        name = path.stem.rsplit(".", 1)[-1]
        if name in known:
            out.setdefault(name, []).append(path)
    return out


def connect_directory(directory: Path) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB with one view per table found anywhere below `directory`."""
    con = duckdb.connect()
    for name, files in _table_files(Path(directory)).items():
        con.execute(
            f'CREATE VIEW "{name}" AS SELECT * FROM read_parquet('
            f"{_files_sql(str(f) for f in files)}, union_by_name = true)"
        )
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


def query_directory(directory: Path, sql: str) -> str:
    """Run SQL over a directory's tables (or a catalog file's views), as aligned text."""
    directory = Path(directory)
    if directory.is_file():
        if directory.suffix == ".parquet":
            raise GrowbwError(f"{directory}: a table, not a run directory or a catalog; query its directory")
        if any(not root.is_dir() for root in _registered(directory)):
            register_runs(directory, [])  # views over runs that are gone would fail every query
        with connect_catalog(directory, read_only=True) as con:
            return _run(con, sql, directory)
    return _run(connect_directory(directory), sql, directory)


def connect_catalog(path: Path, read_only: bool = False) -> duckdb.DuckDBPyConnection:
    """Open a catalog file; one-line errors when it is not one or is busy."""
    try:
        return duckdb.connect(str(path), read_only=read_only)
    except duckdb.Error as err:
        first = str(err).strip().splitlines()[0]
        raise GrowbwError(f"{path}: cannot open the catalog: {first}") from err


def _registered(catalog: Path) -> list[Path]:
    with connect_catalog(catalog, read_only=True) as con:
        try:
            return [Path(r) for (r,) in con.execute("SELECT run_dir FROM growbw_runs").fetchall()]
        except duckdb.CatalogException:
            return []


def _outermost(roots: Iterable[Path]) -> list[Path]:
    """The roots not inside another (whose globs would count their files twice)."""
    roots = sorted(set(roots))
    return [r for r in roots if not any(o != r and r.is_relative_to(o) for o in roots)]


def register_runs(catalog: Path, run_dirs: Iterable[Path]) -> list[str]:
    """Add run directories to the catalog and (re)make its views over every registered
    directory that still exists; the views made."""
    catalog = Path(catalog)
    catalog.parent.mkdir(parents=True, exist_ok=True)
    with connect_catalog(catalog) as con:
        con.execute("CREATE TABLE IF NOT EXISTS growbw_runs (run_dir VARCHAR PRIMARY KEY)")
        for run_dir in run_dirs:
            con.execute(
                "INSERT OR IGNORE INTO growbw_runs VALUES (?)", [str(Path(run_dir).resolve())]
            )
        roots = _outermost(Path(r) for (r,) in con.execute("SELECT run_dir FROM growbw_runs").fetchall())
        tables = {root: _table_files(root) for root in roots if root.is_dir()}
        made = []
        for name, statement in _view_statements().items():
            globs = [str(r / "**" / f"{name}.parquet") for r, found in tables.items() if name in found]
            if globs:
                con.execute(statement.replace("{files}", _files_sql(globs)))
                made.append(name)
            else:
                con.execute(f'DROP VIEW IF EXISTS "{name}"')
        return made


def _cell(value: object) -> str:
    if value is None:
        return "NULL"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
