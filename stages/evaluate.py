"""Stage `evaluate`: a run directory + truth -> metrics.parquet (mistakes as in Table 1)."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from pipeline.errors import GrowbwError
from pipeline.results.evaluate import Evaluation, evaluate_corridors
from pipeline.tables import read_table, write_table
from pipeline.model.truth import load_truth

__all__ = ["evaluate_run"]


def _read(run_dir: Path, name: str) -> pa.Table:
    path = run_dir / f"{name}.parquet"
    if not path.exists():
        msg = f"{run_dir}: not a learned run: {name}.parquet is missing (run growbw learn first)"
        raise GrowbwError(msg)
    return read_table(name, path)


def evaluate_run(run_dir: Path, truth_path: Path, tolerance_m: int = 0) -> Evaluation:
    """Score a learned run against the truth and write its `metrics` table."""
    corridors = _read(run_dir, "corridors")
    run_id = _read(run_dir, "runs")["run_id"][0].as_py()
    truth = load_truth(truth_path)
    evaluation = evaluate_corridors(corridors, truth, str(truth_path), tolerance_m)
    write_table(evaluation.metrics_table(run_id), run_dir / "metrics.parquet")
    return evaluation
