"""`make bench`: benchmarks that report ratios measured in one run (see `stages.benchmarks`).

    python -m stages.bench [--quick] [--json PATH] [--only NAME...] [--workdir DIR]

Prints the machine, each benchmark's figures as it finishes and a table of them all at the
end: measured value, target, PASS or FALL SHORT; `--json` also writes them with the machine
and the package versions. `--quick` runs smaller problems (about a minute).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from stages.benchmarks import (
    BENCHMARKS,
    FULL,
    QUICK,
    format_table,
    machine_info,
    package_versions,
    run_benchmarks,
)
from pipeline.tables import atomic_write_text


def _say(line: str) -> None:
    print(line, flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller problems: about a minute")
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    parser.add_argument("--only", nargs="+", choices=BENCHMARKS, metavar="NAME",
                        help=f"run only these ({', '.join(BENCHMARKS)})")
    parser.add_argument("--workdir", type=Path, help="keep generated logs and tables here (default: a temporary directory)")
    args = parser.parse_args(argv)
    sizes = QUICK if args.quick else FULL
    machine, packages = machine_info(), package_versions()
    _say(f"machine: {machine['usable_cpus']} of {machine['cpu_count']} CPUs, {machine['cpu_model']}, "
         f"{machine['memory_mb'] / 1024:.0f} GiB; Python {machine['python']}")
    _say("packages: " + ", ".join(f"{k} {v}" for k, v in packages.items() if v))
    started = time.perf_counter()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="growbw-bench-"))
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        results = run_benchmarks(args.only or BENCHMARKS, sizes, workdir, _say)
    finally:
        if args.workdir is None:
            shutil.rmtree(workdir, ignore_errors=True)
    seconds = time.perf_counter() - started
    _say(f"\nall benchmarks ({'quick' if args.quick else 'full'}, {seconds:.0f} s):")
    _say(format_table(results))
    if args.json:
        report = {
            "date": datetime.now(UTC).isoformat(timespec="seconds"),
            "quick": args.quick,
            "seconds": seconds,
            "machine": machine,
            "packages": packages,
            "argv": sys.argv[1:] if argv is None else argv,
            "benchmarks": {m.name: m.as_dict() for m in results},
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.json, json.dumps(report, indent=2, default=str) + "\n")
        _say(f"written {args.json}")


if __name__ == "__main__":
    main()
