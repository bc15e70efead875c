"""Stage `localize`: a log and a learned run -> where the robot was, step by step.

The log (or a reports table) is ingested and discretised beside the output, then
localised with the run's `model.json`: the online belief (forward filtering) and the
decoded route (Viterbi) go into `localization.parquet` and `localization.png|svg`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from pipeline.errors import GrowbwError
from pipeline.results.export import LoadedModel, load_model_json
from pipeline.learn.localize import localization_table
from pipeline.logs.reader import TopicOverride
from pipeline.results.plots import localization_figure, save_figure
from pipeline.tables import write_table
from pipeline.model.traces import Trace, read_reports
from stages.discretise import discretise_if_needed
from stages.ingest import ingest_log

__all__ = ["LocalizeOutcome", "load_run_model", "log_traces", "localize_log"]


@dataclass(frozen=True)
class LocalizeOutcome:
    out_dir: Path
    table: pa.Table

    def summary(self) -> str:
        rows = self.table.to_pylist()
        known = [r for r in rows if r["filter_place"] is not None]
        mean_entropy = sum(r["filter_entropy_bits"] for r in known) / max(1, len(known))
        sure = sum(r["filter_probability"] > 0.9 for r in known)
        return (
            f"{len(rows)} steps localised ({len(rows) - len(known)} unexplained): mean belief entropy "
            f"{mean_entropy:.2f} bits, {sure} steps with a place more than 90 % sure -> {self.out_dir}"
        )


def load_run_model(run_dir: Path) -> tuple[LoadedModel, str]:
    """A learned run's model and run id."""
    if not (run_dir / "model.json").exists():
        raise GrowbwError(f"{run_dir}: no model.json: not a learned run (run growbw learn first)")
    stamp = run_dir / "run_id"
    return load_model_json(run_dir / "model.json"), stamp.read_text().strip() if stamp.exists() else ""


def log_traces(
    path: Path, work_dir: Path, topics: TopicOverride | None = None, progress: Callable[[str], None] | None = None
) -> list[Trace]:
    """A log's trace (ingested and discretised into `work_dir/logs/`), or a reports table's."""
    if path.is_file() and path.suffix == ".parquet":
        return read_reports(path)
    ingested = ingest_log(path, work_dir / "logs", topics, progress)
    return read_reports(discretise_if_needed(ingested.directory, ingested.log_id, progress))


def localize_log(
    log: Path,
    run_dir: Path,
    out_dir: Path | None = None,
    topics: TopicOverride | None = None,
    progress: Callable[[str], None] | None = None,
) -> LocalizeOutcome:
    """Localise every trace of a log with a learned run's model."""
    model, run_id = load_run_model(run_dir)
    name = log.name.removesuffix(log.suffix) if log.suffix else log.name
    out_dir = out_dir or run_dir / "localize" / name
    traces = log_traces(log, out_dir, topics, progress)
    tables = [localization_table(model.pomdp, model.params, t, run_id) for t in traces]
    table = pa.concat_tables(tables)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_table(table, out_dir / "localization.parquet")
    save_figure(localization_figure(table.to_pylist(), f"{name} localised with run {run_id}"), out_dir / "localization")
    return LocalizeOutcome(out_dir, table)
