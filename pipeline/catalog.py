"""DuckDB over the project's Parquet tables: views named after the tables."""

from __future__ import annotations

from pathlib import Path

import duckdb

from pipeline.errors import GrowbwError

__all__ = ["connect_directory", "query_directory"]


def _quote(path: Path) -> str:
    return "'" + str(path).replace("'", "''") + "'"


def connect_directory(directory: Path) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB with one view per `*.parquet` file of `directory`."""
    con = duckdb.connect()
    for path in sorted(Path(directory).glob("*.parquet")):
        con.execute(f'CREATE VIEW "{path.stem}" AS SELECT * FROM read_parquet({_quote(path)})')
    return con


def query_directory(directory: Path, sql: str) -> str:
    """Run SQL over a directory's tables and return the result as aligned text."""
    con = connect_directory(directory)
    try:
        rel = con.sql(sql)
    except duckdb.Error as err:
        first = str(err).strip().splitlines()[0]
        raise GrowbwError(f"{directory}: query failed: {first}") from err
    if rel is None:
        return ""
    columns = rel.columns
    rows = rel.fetchall()
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths)).rstrip()]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in cells]
    return "\n".join(lines)


def _cell(value: object) -> str:
    if value is None:
        return "NULL"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
