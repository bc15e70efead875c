"""Stage `learn`: reports tables + a map -> the learned tables of CONTRACT section 5.

Skips the work when the output directory already holds the tables of the same run (the
same inputs, map and settings): a rerun changes nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import pyarrow as pa

from pipeline.check import CheckResult, CheckSettings
from pipeline.check.budget import check_budget, learning_work
from pipeline.errors import MapError, ReportsError
from pipeline.learn.estep import DEFAULT_MEMORY_MB, plan_e_step
from pipeline.learn.evidence import bridged_pieces
from pipeline.learn.fixed_lengths import fix_lengths
from pipeline.learn.grow_bw import LearnResult, LearnSettings, learn
from pipeline.learn.ranges import fixed_bounds, initial_bounds
from pipeline.learn.restarts import learn_robust
from pipeline.hashing import digest_strings, file_digest
from pipeline.learn.inference import model_arrays, unexplained_steps
from pipeline.learn.posteriors import posteriors_table
from pipeline.logs.reader import TopicOverride
from pipeline.results.learned import (
    RunInfo,
    actuator_model_table,
    corridor_lengths_table,
    corridors_table,
    peak_rss_mb,
    prior_symmetries,
    rounds_table,
    runs_table,
    sensor_model_table,
)
from pipeline.results.fine_lengths import fine_lengths, measured_traversals
from pipeline.results.rundir import STAMP, read_stamp, write_stamp
from pipeline.tables import atomic_write_text, make_table, release_arrow_memory, table_schema, write_table
from pipeline.model.pomdp import estimate_pomdp_size, require_fits
from pipeline.model.topomap import TopoMap, load_map
from pipeline.model.traces import Trace, read_reports
from stages.check import REPORTS_LIST, check_learned
from stages.discretise import discretise_if_needed
from stages.ingest import ingest_log

__all__ = ["LEARNED_TABLES", "LearnOutcome", "run_id_for", "learn_reports", "learn_inputs", "find_map", "outputs_line"]

LEARNED_TABLES = (
    "corridors", "corridor_lengths", "sensor_model", "actuator_model", "rounds", "usage",
    "posteriors", "runs", "map_issues",
)


@dataclass(frozen=True)
class LearnOutcome:
    run_id: str
    out_dir: Path
    result: LearnResult | None
    """None when the run was already up to date."""
    usage: pa.Table | None = None
    warnings: tuple[str, ...] = ()
    """What was odd about the inputs (e.g. a log cut by a power cut), one line each."""
    log_names: Mapping[str, str] = field(default_factory=dict)
    """log_id (a content hash) -> the log's file name, where the input was a log."""
    check: CheckResult | None = None
    """What `growbw check` found in the map at the end of learning."""
    corridors: pa.Table | None = None
    """The `corridors` table written (its lengths finer than a metre need the traces)."""

    def summary(self) -> str:
        """A table of learned against sketched lengths, and the run's figures."""
        if self.result is None:
            return f"run {self.run_id}: up to date"
        r = self.result
        lines = [f"{'corridor':<12} {'learned':>7} {'p':>5} {'metres (90 %)':>20} {'sketch':>6}  range"]
        table = self.corridors if self.corridors is not None else corridors_table(r.pomdp, r.params, r.settings, self.run_id)
        for row in table.to_pylist():
            sketch = "" if row["sketch_m"] is None else f"{row['sketch_m']:g}"
            top = f"{row['max_m']}+" if row["open_ended"] else f"{row['max_m']}"
            metres = f"{row['length_m']:.2f} [{row['length_lo_m']:.1f}, {row['length_hi_m']:.1f}]"
            lines.append(
                f"{row['corridor']:<12} {row['learned_length_m']:>7} {row['probability']:>5.2f} "
                f"{metres:>20} {sketch:>6}  [{row['min_m']}, {top}]"
            )
        symmetries = len(prior_symmetries(r.pomdp.topomap, r.settings))
        if symmetries:
            lines.append(
                f"the map looks the same turned {symmetries} other way{'s' if symmetries > 1 else ''} (doors, equal "
                "lengths and priors included): the logs cannot tell those readings apart, and p counts them all "
                "(a sketch_m or node coordinates that differ would tell them apart)"
            )
        if self.usage is not None:
            for u in self.usage.to_pylist():
                lines.append(
                    f"log {self.log_names.get(u['log_id'], u['log_id'])}: used {u['used_steps']} of {u['steps']} steps "
                    f"({100 * u['used_fraction']:.0f} %) in {u['pieces']} piece(s); "
                    f"{u['steps'] - u['usable_steps']} in stretches the map cannot explain, "
                    f"{u['unexplained_steps']} unexplained by the model"
                )
        lines.append(
            f"{r.settings.algorithm}: {r.pomdp.n_states} states, {r.pomdp.n_transitions} transitions, "
            f"{len(r.rounds)} Baum-Welch call(s), {r.iterations} EM iterations, "
            f"{r.steps} steps in {r.traces} trace(s), log-likelihood {r.log_likelihood:.2f}, "
            f"{r.seconds:.1f} s -> {self.out_dir}"
        )
        return "\n".join(lines)


def run_id_for(map_path: Path, input_digests: Sequence[str], settings: LearnSettings) -> str:
    """Identity of a run: map and input contents plus every setting, hashed."""
    return digest_strings([file_digest(map_path), *sorted(input_digests), repr(settings)])[:16]


def _up_to_date(out_dir: Path, run_id: str) -> bool:
    if not all((out_dir / f"{name}.parquet").exists() for name in LEARNED_TABLES):
        return False
    return read_stamp(out_dir) == run_id


def learn_reports(
    report_paths: Sequence[Path],
    map_path: Path,
    out_dir: Path,
    settings: LearnSettings,
    progress: Callable[[str], None] | None = None,
    force: bool = False,
    fixed_lengths: Mapping[str, int] | None = None,
) -> LearnOutcome:
    """Learn from reports tables and write the tables into `out_dir`.

    Each log's stretches that the discretiser flagged unusable carry no evidence; a short
    one is bridged, a long one cuts the log into traces (`pipeline.learn.evidence`);
    `usage` says how much of each log was used. With `fixed_lengths` (corridor -> metres)
    the lengths are not learned but fixed, and only the sensor and actuator models are.
    The map check that follows may do as much E-step work as learning did (every
    start's), at least `FLOOR_WORK` (`pipeline.check.budget`).
    """
    topomap = load_map(map_path)
    extra = [] if fixed_lengths is None else [f"fixed {sorted(fixed_lengths.items())}"]
    run_id = run_id_for(map_path, [file_digest(p) for p in report_paths] + extra, settings)
    if not force and _up_to_date(out_dir, run_id):
        return LearnOutcome(run_id, out_dir, None)
    logs = [t for path in report_paths for t in read_reports(path)]
    pieces = {log.name: bridged_pieces(log, settings.bridge_steps) for log in logs}
    traces = [piece for log in logs for piece in pieces[log.name]]
    if not traces:
        raise ReportsError(f"{report_paths[0]}: no usable steps to learn from")
    if fixed_lengths is not None:
        result = learn(fix_lengths(topomap, fixed_lengths), traces, settings, progress=progress)
        per_step = result.transition_iterations
    else:
        robust = learn_robust(topomap, traces, settings, progress=progress)
        result, per_step = robust.result, sum(r.transition_iterations for r in robust.starts)
    work = learning_work(per_step, result.steps)
    info = RunInfo(run_id=run_id, seed=settings.seed, peak_rss_mb=peak_rss_mb(), e_step_work=work)
    out_dir.mkdir(parents=True, exist_ok=True)
    # from here until the new stamp the directory holds no complete run; the old run's
    # scores belong to it alone
    for stale in (STAMP, "metrics.parquet"):
        (out_dir / stale).unlink(missing_ok=True)
    measured = measured_traversals(result.pomdp, result.params, traces)
    fine = fine_lengths(result.pomdp, result.params.lengths, measured)
    tables = {
        "corridors": corridors_table(result.pomdp, result.params, settings, run_id, fine),
        "corridor_lengths": corridor_lengths_table(result.pomdp, result.params, run_id),
        "sensor_model": sensor_model_table(result.params, run_id),
        "actuator_model": actuator_model_table(result.params, run_id),
        "rounds": rounds_table(result, run_id),
        "usage": usage_table(result, logs, pieces, run_id),
        "posteriors": posteriors_table(result.pomdp, result.params, logs, run_id),
    }
    for name, table in tables.items():
        write_table(table, out_dir / f"{name}.parquet")
    write_table(runs_table(result, info), out_dir / "runs.parquet")
    atomic_write_text(out_dir / REPORTS_LIST, "".join(f"{p.resolve()}\n" for p in report_paths))
    from stages.report import PICTURES, report_run, write_pictures  # noqa: PLC0415 (matplotlib after learning's peak)

    # the pictures that do not show the check's findings are drawn while it runs: its
    # kernels free the GIL that matplotlib holds
    early = ("lengths", "bounds", "entropy")
    with ThreadPoolExecutor(1) as painter:
        drawn = painter.submit(write_pictures, out_dir, topomap, None, early)
        check = check_learned(
            result.pomdp, result.params, logs, out_dir, run_id, settings, CheckSettings(budget_work=check_budget(work)),
        )
        drawn.result()
    report_run(out_dir, result, pictures=[p for p in PICTURES if p not in early])
    # the stamp last: the directory is complete when it says this run
    write_stamp(out_dir, run_id)
    return LearnOutcome(run_id, out_dir, result, tables["usage"], check=check, corridors=tables["corridors"])


def usage_table(
    result: LearnResult, logs: Sequence[Trace], pieces: Mapping[str, Sequence[Trace]], run_id: str
) -> pa.Table:
    """Per log: its steps, the usable ones, those the final model cannot explain, the rest."""
    rows: dict[str, list] = {n: [] for n in table_schema("usage").names}
    arrays = model_arrays(result.pomdp, result.params)
    for log in logs:
        # bridged stretches are in the pieces but carry no evidence: not usable
        usable = min(int(log.usable.sum()), sum(len(p) for p in pieces[log.name]))
        unexplained, parts = 0, 0
        for piece in pieces[log.name]:
            dropped, n = unexplained_steps(arrays, piece)
            unexplained, parts = unexplained + dropped, parts + n
        used = usable - unexplained
        for name, value in (
            ("run_id", run_id), ("log_id", log.name), ("steps", len(log)),
            ("usable_steps", usable), ("unexplained_steps", unexplained), ("used_steps", used),
            ("pieces", parts), ("used_fraction", used / len(log) if len(log) else 0.0),
        ):
            rows[name].append(value)
    return make_table("usage", rows)


SHORTEST_LOG_STEPS = 600
"""Steps of the shortest log worth learning from (about 10 minutes of driving): what a
budget must hold before any log is read."""


def check_memory_before_work(topomap: TopoMap, settings: LearnSettings) -> None:
    """ModelError, before ingest and discretising, if the memory budget cannot hold the
    first model (compiled, then its E-step over SHORTEST_LOG_STEPS steps)."""
    growing = settings.algorithm == "grow-bw"
    bounds = initial_bounds(topomap, settings) if growing else fixed_bounds(topomap, settings)
    size = estimate_pomdp_size(topomap, bounds, settings.corridor_model)
    require_fits(size, settings.memory_mb or DEFAULT_MEMORY_MB, topomap.source)
    plan_e_step(size.n_states, size.n_transitions, SHORTEST_LOG_STEPS, settings.memory_mb, settings.workers, settings.e_step)


def learn_inputs(
    inputs: Sequence[Path],
    map_path: Path,
    out_dir: Path,
    settings: LearnSettings,
    progress: Callable[[str], None] | None = None,
    force: bool = False,
    topics: TopicOverride | None = None,
    fixed_lengths: Mapping[str, int] | None = None,
) -> LearnOutcome:
    """Learn from any mix of logs and reports tables: logs are ingested into
    `out_dir/logs/` and discretised first, each stage skipped when its input is unchanged."""
    topomap = load_map(map_path)  # a bad map fails before any log is read
    if any(not (p.is_file() and p.suffix == ".parquet") for p in inputs):
        check_memory_before_work(topomap, settings)  # and a budget that cannot hold it
    reports, warnings, names = [], [], {}
    for path in inputs:
        if path.is_file() and path.suffix == ".parquet":
            reports.append(path)
            continue
        ingested = ingest_log(path, out_dir / "logs", topics, progress)
        release_arrow_memory()  # the decoded messages: discretising's peak need not sit on them
        warnings += [f"{path}: warning: {w}" for w in ingested.warnings]
        names[ingested.log_id] = path.name
        reports.append(discretise_if_needed(ingested.directory, ingested.log_id, progress))
        release_arrow_memory()  # the log's batches: learning's peak need not sit on them
    outcome = learn_reports(
        reports, map_path, out_dir, settings, progress=progress, force=force, fixed_lengths=fixed_lengths
    )
    return replace(outcome, warnings=tuple(warnings), log_names=names)


def find_map(inputs: Sequence[Path], fallback: Path = Path("data") / "raw" / "map.yaml") -> tuple[Path, str]:
    """The map for logs given without `--map`, found as the nightly batch finds a site's: a
    `map.yaml` beside the first log (for a file inside a ROS 2 bag directory, beside that
    directory), else `fallback`; and where it was found, for the user."""
    first = Path(inputs[0])
    places = [first.parent]
    if first.is_file() and (first.parent / "metadata.yaml").exists():
        places.append(first.parent.parent)
    for place in places:
        candidate = place / "map.yaml"
        if candidate.is_file():
            return candidate, f"found beside {first}"
    if fallback.is_file():
        return fallback, f"none beside {first}: the default {fallback}"
    raise MapError(
        f"{first}: no map given (--map, or MAP= for make learn) and no map.yaml beside it "
        f"nor {fallback}"
    )


def outputs_line(out_dir: Path) -> str:
    """Where a run's outputs are, for the last lines of `learn`."""
    shown = [n for n in ("report.html", "map.mcap", "model.json", "plots/") if (out_dir / n.rstrip("/")).exists()]
    return f"outputs in {out_dir}/: {', '.join(shown)} and the tables (*.parquet)"
