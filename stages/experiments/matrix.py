"""`make matrix`: every example building x sensor x container, simulated, learned, scored.

    python -m stages.experiments.matrix [--seeds 3] [--coverage 1 2] [--buildings ...] [--sensors ...]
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

import json
import math
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import pyarrow.parquet as pq
import typer

from pipeline.hashing import digest_strings
from pipeline.results.calibration import calibration
from pipeline.learn.grow_bw import LearnSettings
from pipeline.sim.profiles import PROFILES
from pipeline.sim.variants import BUILDINGS
from pipeline.tables import atomic_write_text
from stages import batchjob
from stages.evaluate import evaluate_run
from stages.learn import learn_inputs
from stages.simulate import simulate_log

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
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
    probabilities: tuple[float, ...] = ()
    """Per corridor: the reported probability of its most probable length."""
    errors_m: tuple[int, ...] = ()
    """Per corridor: most probable length minus the true one."""
    fine_errors_m: tuple[float, ...] = ()
    """Per corridor: `length_m` minus the true length."""
    covered: tuple[bool, ...] = ()
    """Per corridor: whether [length_lo_m, length_hi_m] holds the true length."""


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
        tuple(s.probability for s in ev.scores), tuple(s.error_m for s in ev.scores),
        tuple(float(s.fine_error_m or 0.0) for s in ev.scores), tuple(bool(s.covered) for s in ev.scores),
    )


def honesty(rows: list[MatrixRow]) -> str:
    """Calibration over every corridor of every run (one container per run: the others
    give identical tables), and the two honesty targets."""
    first: dict[tuple[str, str, str, str, int, int], MatrixRow] = {}
    for r in sorted(rows, key=lambda r: r.container):
        first.setdefault((r.building, r.variant, r.profile, r.sensor, r.coverage, r.seed), r)
    p = [x for r in first.values() for x in r.probabilities]
    err = [e for r in first.values() for e in r.errors_m]
    cal = calibration(p, [e == 0 for e in err])
    sure = [e for x, e in zip(p, err) if x >= 0.9]
    wrong_but_sure = sum(1 for x, e in zip(p, err) if x >= 0.6 and abs(e) > 1)
    share = f"{100 * sum(e == 0 for e in sure) / len(sure):.1f} %" if sure else "-"
    fine = [abs(e) for r in first.values() for e in r.fine_errors_m]
    covered = [c for r in first.values() for c in r.covered]
    return "\n".join([
        cal.format(),
        f"reported p >= 0.9: {len(sure)} corridors, exactly right {share} (target >= 95 %)",
        f"more than 1 m wrong with p >= 0.6: {wrong_but_sure} (target 0)",
        f"length_m: median |length_m - truth| {statistics.median(fine) if fine else math.nan:.3f} m (target <= 0.25 m); "
        f"90 % interval holds the truth in {100 * sum(covered) / max(1, len(covered)):.1f} % of {len(covered)} corridors "
        "(target >= 90 %)",
    ])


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


app = batchjob.batch_app()
MULTI = {"--coverage", "--buildings", "--sensors", "--containers", "--variants", "--profiles"}


@app.command()
def main(
    seeds: Annotated[int, typer.Option(min=1, help="seeds per building, sensor, container and coverage")] = 3,
    coverage: Annotated[list[int], typer.Option(min=1, help="traversals of every corridor (several: 1 2)")] = [1, 2],  # noqa: B006
    buildings: Annotated[list[str], typer.Option(help="example buildings")] = ["koenig96", "hallway", "hospital"],  # noqa: B006
    sensors: Annotated[list[str], typer.Option(help="laser, sonar")] = ["laser", "sonar"],  # noqa: B006
    containers: Annotated[list[str], typer.Option(help="mcap, ros2db3, ros1, ros2")] = ["mcap", "ros2db3", "ros1"],  # noqa: B006
    variants: Annotated[list[str], typer.Option(help=f"building variants: {', '.join(BUILDINGS)} (pipeline.sim.variants)")] = ["plain"],  # noqa: B006
    profiles: Annotated[list[str], typer.Option(help=f"robot profiles: {', '.join(PROFILES)} (pipeline.sim.profiles)")] = ["default"],  # noqa: B006
    no_xy: Annotated[bool, typer.Option("--no-xy", help="ignore the maps' sketch coordinates: learn from the topology alone")] = False,
    jobs: Annotated[int, typer.Option(min=1, help="runs at once (processes)")] = 2,
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the rows as JSON")] = None,
) -> None:
    """Every example building x sensor x container, simulated, learned, scored."""
    unknown = [v for v in variants if v not in BUILDINGS] + [p for p in profiles if p not in PROFILES]
    if unknown:
        raise typer.BadParameter(f"{unknown[0]!r} is no building variant or robot profile")
    with tempfile.TemporaryDirectory(prefix="growbw-matrix-") as workdir:
        work = [
            (b, s, c, cov, seed, workdir, v, p, not no_xy)
            for b in buildings for v in variants for p in profiles for s in sensors
            for cov in coverage for seed in range(1, seeds + 1) for c in containers
        ]
        with ProcessPoolExecutor(jobs) as pool:
            rows = list(pool.map(run_one, work))
    print(format_rows(rows))
    print(honesty(rows))
    if json_path:
        atomic_write_text(json_path, json.dumps([asdict(r) for r in rows], indent=2) + "\n")


if __name__ == "__main__":
    batchjob.run(app, "python -m stages.experiments.matrix", MULTI)
