"""Stage `learn`: reports tables + a map -> the learned tables of CONTRACT section 5.

Skips the work when the output directory already holds the tables of the same run (the
same inputs, map and settings): a rerun changes nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

from pipeline.errors import GrowbwError
from pipeline.grow_bw import LearnResult, LearnSettings, learn
from pipeline.hashing import digest_strings, file_digest
from pipeline.results import (
    RunInfo,
    actuator_model_table,
    corridor_lengths_table,
    corridors_table,
    peak_rss_mb,
    rounds_table,
    runs_table,
    sensor_model_table,
)
from pipeline.tables import write_table
from pipeline.topomap import load_map
from pipeline.traces import Trace, read_reports

__all__ = ["LEARNED_TABLES", "LearnOutcome", "run_id_for", "learn_reports", "learn_inputs"]

LEARNED_TABLES = ("corridors", "corridor_lengths", "sensor_model", "actuator_model", "rounds", "runs")


@dataclass(frozen=True)
class LearnOutcome:
    run_id: str
    out_dir: Path
    result: LearnResult | None
    """None when the run was already up to date."""

    def summary(self) -> str:
        """A table of learned against sketched lengths, and the run's figures."""
        if self.result is None:
            return f"run {self.run_id}: up to date"
        r = self.result
        lines = [f"{'corridor':<12} {'learned':>7} {'p':>5} {'sketch':>6}  range"]
        for row in corridors_table(r).to_pylist():
            sketch = "" if row["sketch_m"] is None else f"{row['sketch_m']:g}"
            top = f"{row['max_m']}+" if row["open_ended"] else f"{row['max_m']}"
            lines.append(
                f"{row['corridor']:<12} {row['learned_length_m']:>7} {row['probability']:>5.2f} "
                f"{sketch:>6}  [{row['min_m']}, {top}]"
            )
        lines.append(
            f"{r.settings.algorithm}: {r.pomdp.n_states} states, {r.pomdp.n_transitions} transitions, "
            f"{len(r.rounds)} Baum-Welch call(s), {r.iterations} EM iterations, "
            f"{r.steps} steps in {r.traces} trace(s), {r.seconds:.1f} s -> {self.out_dir}"
        )
        return "\n".join(lines)


def run_id_for(map_path: Path, input_digests: Sequence[str], settings: LearnSettings) -> str:
    """Identity of a run: map and input contents plus every setting, hashed."""
    return digest_strings([file_digest(map_path), *sorted(input_digests), repr(settings)])[:16]


def _up_to_date(out_dir: Path, run_id: str) -> bool:
    if not all((out_dir / f"{name}.parquet").exists() for name in LEARNED_TABLES):
        return False
    try:
        return pq.read_table(out_dir / "runs.parquet", columns=["run_id"])["run_id"].to_pylist() == [run_id]
    except Exception:  # an unreadable table means: learn again
        return False


def learn_reports(
    report_paths: Sequence[Path],
    map_path: Path,
    out_dir: Path,
    settings: LearnSettings,
    progress: Callable[[str], None] | None = None,
    force: bool = False,
    traces: Sequence[Trace] | None = None,
    input_digests: Sequence[str] | None = None,
) -> LearnOutcome:
    """Learn from reports tables (or given traces) and write the tables into `out_dir`."""
    topomap = load_map(map_path)
    digests = list(input_digests) if input_digests is not None else [file_digest(p) for p in report_paths]
    run_id = run_id_for(map_path, digests, settings)
    if not force and _up_to_date(out_dir, run_id):
        return LearnOutcome(run_id, out_dir, None)
    if traces is None:
        traces = [t for path in report_paths for t in read_reports(path)]
    result = learn(topomap, traces, settings, progress=progress)
    info = RunInfo(run_id=run_id, seed=settings.seed, peak_rss_mb=peak_rss_mb())
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = {
        "corridors": corridors_table(result),
        "corridor_lengths": corridor_lengths_table(result),
        "sensor_model": sensor_model_table(result.params),
        "actuator_model": actuator_model_table(result.params),
        "rounds": rounds_table(result, run_id),
    }
    for name, table in tables.items():
        write_table(table, out_dir / f"{name}.parquet")
    # runs last: its run_id marks the directory as complete
    write_table(runs_table(result, info), out_dir / "runs.parquet")
    return LearnOutcome(run_id, out_dir, result)


def learn_inputs(
    inputs: Sequence[Path],
    map_path: Path,
    out_dir: Path,
    settings: LearnSettings,
    progress: Callable[[str], None] | None = None,
    force: bool = False,
) -> LearnOutcome:
    """Learn from any mix of inputs; for now reports tables (`.parquet`)."""
    reports = []
    for path in inputs:
        if path.is_file() and path.suffix == ".parquet":
            reports.append(path)
        else:
            raise GrowbwError(f"{path}: not a reports table (.parquet from growbw discretise)")
    return learn_reports(reports, map_path, out_dir, settings, progress=progress, force=force)
