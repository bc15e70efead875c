"""`make matrix`: every example building x sensor x container, simulated, learned, scored.

    python -m stages.matrix [--seeds 3] [--coverage 1 2] [--buildings ...] [--sensors ...]
        [--containers ...] [--variants plain ...] [--profiles default ...] [--no-xy]
        [--jobs 2] [--json FILE]

`--variants` draws the buildings as real ones are (`pipeline.sim.variants`: narrow, bends,
rooms, real) and `--profiles` drives other robots (`pipeline.sim.profiles`: worn-pioneer,
room-visitor, keyframes, real): every variant x profile is a row; `--no-xy` learns without
the map's sketch.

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

from pipeline.hashing import digest_strings
from pipeline.learn.grow_bw import LearnSettings
from pipeline.sim.profiles import PROFILES
from pipeline.sim.variants import BUILDINGS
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
    variant: str = "plain"
    profile: str = "default"
    use_xy: bool = True


def _digest_tables(directory: Path, names: tuple[str, ...]) -> str:
    """A digest of tables' contents, identifiers aside (they name the container's bytes)."""
    parts = []
    for name in names:
        table = pq.read_table(directory / f"{name}.parquet")
        parts += [repr(table[c].to_pylist()) for c in table.column_names if c not in ("run_id", "log_id")]
    return digest_strings(parts)[:16]


def run_one(job: tuple) -> MatrixRow:
    building, sensor, container, coverage, seed, workdir, *twin = job
    variant, profile, use_xy = twin if twin else ("plain", "default", True)
    started = time.perf_counter()
    base = EXAMPLES / building
    where = Path(workdir) / f"{building}-{variant}-{profile}-{sensor}-{container}-c{coverage}-s{seed}"
    log = where / f"run{SUFFIX[container]}"
    simulate_log(base / "map.yaml", base / "truth.csv", log, seed, coverage, sensor, container, profile=profile, building=variant)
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
        variant, profile, use_xy,
    )


def format_rows(rows: list[MatrixRow]) -> str:
    twins = any((r.variant, r.profile) != ("plain", "default") for r in rows)
    head = f"{'building':<9} {'variant':<7} {'profile':<12} " if twins else f"{'building':<9} "
    lines = [f"{head}{'sensor':<6} {'cov':>3} | {'container':<8} | mistakes per seed (max error m) | used | identical"]
    keys = sorted({(r.building, r.variant, r.profile, r.sensor, r.coverage) for r in rows})
    for b, v, p, s, c in keys:
        group = [r for r in rows if (r.building, r.variant, r.profile, r.sensor, r.coverage) == (b, v, p, s, c)]
        name = f"{b:<9} {v:<7} {p:<12}" if twins else f"{b:<9}"
        for container in sorted({r.container for r in group}):
            rs = sorted((r for r in group if r.container == container), key=lambda r: r.seed)
            cells = " ".join(f"{r.corridor_mistakes}/{r.corridors}({r.max_error_m})" for r in rs)
            used = sum(r.used_fraction for r in rs) / len(rs)
            same = all(
                len({x.tables_digest for x in group if x.seed == r.seed}) == 1
                and len({x.reports_digest for x in group if x.seed == r.seed}) == 1
                for r in rs
            )
            lines.append(f"{name} {s:<6} {c:>3} | {container:<8} | {cells:<32} | {100 * used:3.0f}% | {'yes' if same else 'NO'}")
    for cov in sorted({r.coverage for r in rows}):
        at = [r for r in rows if r.coverage == cov]
        worst = max(r.corridor_mistakes for r in at)
        lines.append(f"coverage {cov}: at most {worst} corridor mistake(s) per run; "
                     f"largest error {max(r.max_error_m for r in at)} m")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--coverage", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--buildings", nargs="+", default=["koenig96", "hallway", "hospital"])
    parser.add_argument("--sensors", nargs="+", default=["laser", "sonar"])
    parser.add_argument("--containers", nargs="+", default=["mcap", "ros2db3", "ros1"])
    parser.add_argument("--variants", nargs="+", default=["plain"], choices=list(BUILDINGS), help="building variants (pipeline.sim.variants)")
    parser.add_argument("--profiles", nargs="+", default=["default"], choices=list(PROFILES), help="robot profiles (pipeline.sim.profiles)")
    parser.add_argument("--no-xy", action="store_true", help="learn without the map's sketch coordinates")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="growbw-matrix-") as workdir:
        jobs = [
            (b, s, c, cov, seed, workdir, v, p, not args.no_xy)
            for b in args.buildings for v in args.variants for p in args.profiles for s in args.sensors
            for cov in args.coverage for seed in range(1, args.seeds + 1) for c in args.containers
        ]
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run_one, jobs))
    print(format_rows(rows))
    if args.json:
        atomic_write_text(args.json, json.dumps([asdict(r) for r in rows], indent=2) + "\n")


if __name__ == "__main__":
    main()
