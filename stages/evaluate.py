"""Stage `evaluate`: a run directory (or a fleet version) + truth -> metrics.parquet
(mistakes as in Table 1), and the run's pictures and report redrawn with the score and
the mistakes marked at the same tolerance."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from pipeline.errors import GrowbwError
from pipeline.model.truth import load_truth
from pipeline.results.evaluate import Evaluation, evaluate_corridors
from pipeline.results.rundir import require_run
from pipeline.tables import read_table, write_table
from stages.report import report_run

__all__ = ["evaluate_run"]


def _read(run_dir: Path, name: str) -> pa.Table:
    path = run_dir / f"{name}.parquet"
    if not path.exists():
        msg = f"{run_dir}: not a learned run: {name}.parquet is missing (run growbw learn first)"
        raise GrowbwError(msg)
    return read_table(name, path)


def evaluate_run(run_dir: Path, truth_path: Path, tolerance_m: int = 0, report: bool = True) -> Evaluation:
    """Score a complete run against the truth, write its `metrics` table, and (`report`)
    redraw its report with the score."""
    run_id = require_run(run_dir)
    corridors = _read(run_dir, "corridors")
    truth = load_truth(truth_path)
    evaluation = evaluate_corridors(corridors, truth, str(truth_path), tolerance_m)
    write_table(evaluation.metrics_table(run_id, str(Path(truth_path).resolve())), run_dir / "metrics.parquet")
    if report:
        report_run(run_dir, None, truth_path, tolerance_m)
    return evaluation
