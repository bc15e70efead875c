"""`make bench`: benchmarks that report ratios measured in one run (see `stages.bench`).

    python -m stages.bench [--quick] [--json PATH] [--only NAME...] [--workdir DIR]

Prints the machine, each benchmark's figures as it finishes and a table of them all at the
end: measured value, target, PASS or FALL SHORT; `--json` also writes them with the machine
and the package versions. `--quick` runs smaller problems (about a minute).
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated

import typer

from pipeline.tables import atomic_write_text
from stages import batchjob, bench
from stages.bench.harness import format_table, machine_info, package_versions, run_benchmarks

app = batchjob.batch_app()


def _say(line: str) -> None:
    print(line, flush=True)


def _selected(names: list[str]) -> list[str]:
    """The benchmarks named (all when none), in the registry's order; unknown names refused."""
    wanted = {n for name in names for n in name.split(",") if n}
    unknown = sorted(wanted - set(bench.BENCHMARKS))
    if unknown:
        msg = f"no benchmark {', '.join(unknown)} (there are {', '.join(bench.BENCHMARKS)})"
        raise typer.BadParameter(msg, param_hint="--only")
    return [n for n in bench.BENCHMARKS if n in wanted or not wanted]


@app.command()
def main(
    only: Annotated[list[str] | None, typer.Option("--only", metavar="NAME", help=f"run only these: {', '.join(bench.BENCHMARKS)}", show_default=False)] = None,
    quick: Annotated[bool, typer.Option("--quick", help="smaller problems: about a minute")] = False,
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
    workdir: Annotated[Path | None, typer.Option(help="keep generated logs and tables here (default: a temporary directory)")] = None,
) -> None:
    """Benchmarks that report ratios measured in one run: measured value, target, PASS or FALL SHORT."""
    selected = _selected(only or [])
    sizes = bench.QUICK if quick else bench.FULL
    machine, packages = machine_info(), package_versions()
    _say(f"machine: {machine['usable_cpus']} of {machine['cpu_count']} CPUs, {machine['cpu_model']}, "
         f"{machine['memory_mb'] / 1024:.0f} GiB; Python {machine['python']}")
    _say("packages: " + ", ".join(f"{k} {v}" for k, v in packages.items() if v))
    started = time.perf_counter()
    scratch = workdir or Path(tempfile.mkdtemp(prefix="growbw-bench-"))
    scratch.mkdir(parents=True, exist_ok=True)
    try:
        results = run_benchmarks({n: bench.BENCHMARKS[n] for n in selected}, sizes, scratch, _say)
    finally:
        if workdir is None:
            shutil.rmtree(scratch, ignore_errors=True)
    seconds = time.perf_counter() - started
    _say(f"\nall benchmarks ({'quick' if quick else 'full'}, {seconds:.0f} s):")
    _say(format_table(results))
    if json_path:
        report = {
            "date": datetime.now(UTC).isoformat(timespec="seconds"),
            "quick": quick,
            "seconds": seconds,
            "machine": machine,
            "packages": packages,
            "argv": sys.argv[1:],
            "benchmarks": {m.name: m.as_dict() for m in results},
        }
        json_path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(json_path, json.dumps(report, indent=2, default=str) + "\n")
        _say(f"written {json_path}")


if __name__ == "__main__":
    batchjob.run(app, "python -m stages.bench", multi={"--only"})
