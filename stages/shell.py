"""`growbw query DIR` without SQL: an interactive session over a run's (or a catalog's)
views, for who has no `duckdb` client. Statements end with `;` and may span lines;
`.tables` lists the views, `.quit` (or end of input) ends. A failing statement prints its
one-line error and the session goes on."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import duckdb

from pipeline.results.catalog import format_relation, open_for_query

__all__ = ["query_shell"]

Say = Callable[[str], None]


def query_shell(target: Path, lines: TextIO, echo: Say, say: Say) -> None:
    """Read statements from `lines` and print each result, until `.quit` or the end."""
    interactive = lines.isatty()
    if interactive:
        say(f"growbw query {target}: SQL ending in ';', .tables, .quit")
    with open_for_query(target, say) as con:
        pending: list[str] = []
        while True:
            if interactive:
                sys.stderr.write("   ...> " if pending else "growbw> ")
                sys.stderr.flush()
            line = lines.readline()
            if not line:
                break
            text = line.strip()
            if not pending and text in (".quit", ".exit", "\\q"):
                break
            if not pending and text == ".tables":
                rows = con.execute("SELECT view_name FROM duckdb_views() WHERE NOT internal ORDER BY 1").fetchall()
                echo("  ".join(r[0] for r in rows))
                continue
            if not text:
                continue
            pending.append(line)
            if not text.endswith(";"):
                continue
            statement, pending = "".join(pending), []
            try:
                echo(format_relation(con.sql(statement)))
            except duckdb.Error as err:
                say(f"error: {str(err).strip().splitlines()[0]}")
        if pending:
            say("error: the last statement has no ';' and was not run")
