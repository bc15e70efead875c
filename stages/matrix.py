"""`make matrix`: every example building x sensor x container, simulated, learned, scored.

    python -m stages.matrix [--seeds 3] [--coverage 1 2] [--buildings ...] [--sensors ...]
        [--containers ...] [--jobs 2] [--json FILE]

Each run simulates a log with `growbw simulate`'s stage, learns it with `growbw learn`'s
(ingest, discretise, GROW-BW) and scores it with `growbw evaluate`'s. Also checks that one
recording written in every container gives identical reports and learned tables.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import pyarrow.parquet as pq

from pipeline.learn.grow_bw import LearnSettings
from pipeline.hashing import digest_strings
from pipeline.results.calibration import calibration
from pipeline.tables import atomic_write_text
from stages.evaluate import evaluate_run
from stages.learn import learn_inputs
from stages.simulate import simulate_log

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SUFFIX = {"mcap": ".mcap", "ros1": ".bag", "ros2db3": "", "ros2": ""}
COMPARED = ("corridors", "corridor_lengths", "sensor_model", "actuator_model")


@dataclass(frozen=True)
class MatrixRow:
    building: str
    sensor: str
    container: str
    coverage: int
    seed: int
    corridors: int
    corridor_mistakes: int
    group_mistakes: int
    max_error_m: int
    used_fraction: float
    states: int
    seconds: float
    reports_digest: str
    tables_digest: str
    probabilities: tuple[float, ...] = ()
    """Per corridor: the reported probability of its most probable length."""
    errors_m: tuple[int, ...] = ()
    """Per corridor: most probable length minus the true one."""


def _digest_tables(directory: Path, names: tuple[str, ...]) -> str:
    """A digest of tables' contents, identifiers aside (they name the container's bytes)."""
    parts = []
    for name in names:
        table = pq.read_table(directory / f"{name}.parquet")
        parts += [repr(table[c].to_pylist()) for c in table.column_names if c not in ("run_id", "log_id")]
    return digest_strings(parts)[:16]


def run_one(job: tuple[str, str, str, int, int, str, bool]) -> MatrixRow:
    building, sensor, container, coverage, seed, workdir, use_xy = job
    started = time.perf_counter()
    base = EXAMPLES / building
    where = Path(workdir) / f"{building}-{sensor}-{container}-c{coverage}-s{seed}"
    log = where / f"run{SUFFIX[container]}"
    simulate_log(base / "map.yaml", base / "truth.csv", log, seed, coverage, sensor, container)
    learn_inputs([log], base / "map.yaml", where / "out", LearnSettings(seed=seed, use_xy=use_xy))
    ev = evaluate_run(where / "out", base / "truth.csv")
    usage = pq.read_table(where / "out" / "usage.parquet").to_pylist()[0]
    reports = next((where / "out" / "logs").glob("*/reports.parquet"))
    runs = pq.read_table(where / "out" / "runs.parquet").to_pylist()[0]
    return MatrixRow(
        building, sensor, container, coverage, seed, len(ev.scores), ev.corridor_mistakes,
        ev.group_mistakes, ev.max_error_m, usage["used_fraction"], runs["states"],
        time.perf_counter() - started,
        _digest_tables(reports.parent, ("reports",)), _digest_tables(where / "out", COMPARED),
        tuple(s.probability for s in ev.scores), tuple(s.error_m for s in ev.scores),
    )


def honesty(rows: list[MatrixRow]) -> str:
    """Calibration over every corridor of every run (one container per run: the others
    give identical tables), and the two honesty targets."""
    first = {}
    for r in sorted(rows, key=lambda r: r.container):
        first.setdefault((r.building, r.sensor, r.coverage, r.seed), r)
    p = [x for r in first.values() for x in r.probabilities]
    err = [e for r in first.values() for e in r.errors_m]
    cal = calibration(p, [e == 0 for e in err])
    sure = [e for x, e in zip(p, err) if x >= 0.9]
    wrong_but_sure = sum(1 for x, e in zip(p, err) if x >= 0.6 and abs(e) > 1)
    share = f"{100 * sum(e == 0 for e in sure) / len(sure):.1f} %" if sure else "-"
    return "\n".join([
        cal.format(),
        f"reported p >= 0.9: {len(sure)} corridors, exactly right {share} (target >= 95 %)",
        f"more than 1 m wrong with p >= 0.6: {wrong_but_sure} (target 0)",
    ])


def format_rows(rows: list[MatrixRow]) -> str:
    lines = [f"{'building':<9} {'sensor':<6} {'cov':>3} | {'container':<8} | mistakes per seed (max error m) | used | identical"]
    keys = sorted({(r.building, r.sensor, r.coverage) for r in rows})
    for b, s, c in keys:
        group = [r for r in rows if (r.building, r.sensor, r.coverage) == (b, s, c)]
        for container in sorted({r.container for r in group}):
            rs = sorted((r for r in group if r.container == container), key=lambda r: r.seed)
            cells = " ".join(f"{r.corridor_mistakes}/{r.corridors}({r.max_error_m})" for r in rs)
            used = sum(r.used_fraction for r in rs) / len(rs)
            same = all(
                len({x.tables_digest for x in group if x.seed == r.seed}) == 1
                and len({x.reports_digest for x in group if x.seed == r.seed}) == 1
                for r in rs
            )
            lines.append(f"{b:<9} {s:<6} {c:>3} | {container:<8} | {cells:<32} | {100 * used:3.0f}% | {'yes' if same else 'NO'}")
    at2 = [r for r in rows if r.coverage == 2]
    if at2:
        worst = max(r.corridor_mistakes for r in at2)
        lines.append(f"coverage 2: at most {worst} corridor mistake(s) per run; "
                     f"largest error {max(r.max_error_m for r in at2)} m")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--coverage", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--buildings", nargs="+", default=["koenig96", "hallway", "hospital"])
    parser.add_argument("--sensors", nargs="+", default=["laser", "sonar"])
    parser.add_argument("--containers", nargs="+", default=["mcap", "ros2db3", "ros1"])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    parser.add_argument("--no-xy", action="store_true", help="ignore the maps' sketch coordinates")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="growbw-matrix-") as workdir:
        jobs = [
            (b, s, c, cov, seed, workdir, not args.no_xy)
            for b in args.buildings for s in args.sensors for cov in args.coverage
            for seed in range(1, args.seeds + 1) for c in args.containers
        ]
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run_one, jobs))
    print(format_rows(rows))
    print(honesty(rows))
    if args.json:
        atomic_write_text(args.json, json.dumps([asdict(r) for r in rows], indent=2) + "\n")


if __name__ == "__main__":
    main()
