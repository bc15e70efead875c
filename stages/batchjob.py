"""Running a batch job (an experiment, the bench) as a typer command, as the CLI is.

Their options that take several values keep argparse's spelling, `--coverage 1 2`, which
typer reads as `--coverage 1 --coverage 2`: `run` spreads the one into the other first.
"""

from __future__ import annotations

import sys
from collections.abc import Collection, Sequence

import typer

__all__ = ["batch_app", "spread_values", "run"]


def batch_app() -> typer.Typer:
    """A typer app for one batch job, configured as the `growbw` CLI is."""
    return typer.Typer(add_completion=False, pretty_exceptions_show_locals=False, rich_markup_mode=None)


def spread_values(argv: Sequence[str], multi: Collection[str]) -> list[str]:
    """`--opt a b --x` -> `--opt a --opt b --x` for the options in `multi`."""
    out: list[str] = []
    option = None
    for arg in argv:
        if arg.startswith("-"):
            option = arg if arg in multi else None
            out.append(arg)
        elif option is not None and out[-1] != option:
            out += [option, arg]
        else:
            out.append(arg)
    return out


def run(app: typer.Typer, prog_name: str, multi: Collection[str] = (), argv: Sequence[str] | None = None) -> None:
    """Run `app` on `argv` (default: the command line), several-valued options spread."""
    args = spread_values(sys.argv[1:] if argv is None else argv, multi)
    app(args=args, prog_name=prog_name)
