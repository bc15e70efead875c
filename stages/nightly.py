"""Stage `nightly`: every robot of a site, every night: `FLEET/<robot>/<night>/<log>`.

Incremental and idempotent. The catalog (a DuckDB file) records every log by its content
hash (`fleet_logs`); a new log is ingested and discretised (a task per log, on Dask), a
known one skipped. Then each night with new logs, in order, is learned (`pipeline.fleet.learner`:
the site's distance model shared, each robot's sensor and actuator models its own),
starting from the last night's model, and written as a new model version
(`WORKSPACE/<site>/versions/<n>-<night>/`); old versions stay, and `fleet_versions` lists
them. A second run after a successful one finds nothing new and changes nothing.

Faults. A log that cannot be read is recorded failed with its one-line error and the
others go on. Every step is committed on its own (`pipeline.fleet.ledger`), so a run
killed at any point (kill -9) and started again finishes the work with nothing lost and
nothing counted twice. Two runs on one catalog at once: the second refuses with a clear
message (or, with `wait`, waits its turn).

This stage only orders the work: the ledger, the learner, health and the version
directories are `pipeline.fleet`'s; the per-log task (`process_log`) runs the ingest and
discretise stages.
"""

from __future__ import annotations

import contextlib
import time
from collections import deque
from collections.abc import Callable
from typing import Any
from dataclasses import dataclass, field, replace
from pathlib import Path

import duckdb

from pipeline.check import check_summary
from pipeline.errors import GrowbwError, LogError
from pipeline.fleet import ledger
from pipeline.fleet.health import health_rows
from pipeline.fleet.learner import NightResult, learn_night
from pipeline.fleet.ledger import FleetLog, catalog_lock, crash_point
from pipeline.fleet.state import as_saved, read_state
from pipeline.fleet.versions import night_traces, version_check, version_dir, write_version
from pipeline.hashing import tree_files
from pipeline.learn.grow_bw import LearnSettings
from pipeline.model.topomap import TopoMap, load_map
from pipeline.model.traces import Trace
from pipeline.results.catalog import DEFAULT_CATALOG, BriefConnection, CatalogBusy, queue_runs, register_runs
from pipeline.tables import read_table
from stages.discretise import discretise_if_needed
from stages.ingest import ingest_log

__all__ = ["FleetLog", "NightlyOutcome", "discover", "process_log", "nightly"]

Progress = Callable[[str], None]


def discover(fleet_dir: Path) -> list[FleetLog]:
    """Every `FLEET/<robot>/<night>/<log>`, in a fixed order: `.mcap` and `.bag` files and
    directories (ROS 2 bags); other files (notes, a simulator's true routes) are no logs."""
    if not fleet_dir.is_dir():
        raise GrowbwError(f"{fleet_dir}: no such fleet directory")
    logs = []
    for robot in sorted(p for p in fleet_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for night in sorted(p for p in robot.iterdir() if p.is_dir() and not p.name.startswith(".")):
            for entry in sorted(p for p in night.iterdir() if not p.name.startswith(".")):
                if entry.is_dir() or entry.suffix in (".mcap", ".bag"):
                    logs.append(FleetLog(robot.name, night.name, entry))
    return logs


def process_log(path: str, work_dir: str) -> dict:
    """A task: ingest and discretise one log; its reports table, or its one-line error."""
    try:
        ingested = ingest_log(Path(path), Path(work_dir))
        reports = discretise_if_needed(ingested.directory, ingested.log_id)
        return {"status": "ready", "log_id": ingested.log_id, "reports": str(reports), "error": None}
    except (LogError, GrowbwError) as err:
        return {"status": "failed", "log_id": None, "reports": None, "error": str(err)}


@dataclass
class NightlyOutcome:
    """What a nightly run did."""

    new_logs: int = 0
    failed: list[str] = field(default_factory=list)
    versions: list[tuple[int, str, Path]] = field(default_factory=list)
    health: list[dict] = field(default_factory=list)
    checks: list[str] = field(default_factory=list)
    """Per new version: its map check in a line (its findings: the version's `map_issues`)."""
    lengths: list[str] = field(default_factory=list)
    """Per new version: its learned lengths and where its report is."""

    def summary(self) -> str:
        lines = []
        if not self.new_logs and not self.versions:
            lines.append("nothing new: every log is already learned")
        else:
            lines.append(f"{self.new_logs} new log(s), {len(self.failed)} failed, {len(self.versions)} new model version(s)")
        lines += [f"failed: {e}" for e in self.failed]
        for k, (v, night, d) in enumerate(self.versions):
            lines.append(f"version {v} (night {night}) -> {d}")
            lines += [f"  {line}" for line in self.checks[k:k + 1]]
            lines += self.lengths[k:k + 1]
        lines += [
            f"health: robot {h['robot']} on night {h['night']}: sensor model {h['sensor_from_fleet']:.2f} from the fleet's"
            " -- FLAGGED, check its sensors" for h in self.health if h["flagged"]
        ]
        return "\n".join(lines)


def _prepare_logs(
    con: duckdb.DuckDBPyConnection, site: str, workspace: Path, client: Any, outcome: NightlyOutcome, progress: Progress
) -> None:
    """Ingest and discretise every new log, a task each; record each as it finishes."""
    rows = ledger.new_logs(con, site)
    if not rows:
        return
    work = lambda digest: str(workspace / "logs" / digest.split(":")[-1][:16])  # noqa: E731
    if client is None:
        results = ((digest, process_log(path, work(digest))) for digest, path in rows)
    else:
        from dask.distributed import as_completed  # noqa: PLC0415 (dask is slow to import)

        # the biggest logs first, so that no worker is left with a long one at the end
        by_size = sorted(rows, key=lambda row: sum(f.stat().st_size for f in tree_files(Path(row[1]))), reverse=True)
        futures = {client.submit(process_log, path, work(digest), pure=False): digest for digest, path in by_size}
        results = ((futures[f], f.result()) for f in as_completed(futures))
    for k, (digest, r) in enumerate(results, start=1):
        ledger.record_prepared(con, site, digest, r)
        if r["error"]:
            outcome.failed.append(r["error"])
        progress(f"log {k} of {len(rows)}: {r['status']}")
        crash_point(f"prepared:{k}")


_Later = Callable[[], Any]
"""A result to wait for: a task's on the cluster, or one computed here already."""


def _later(client: Any, fn: Callable[..., Any], *args: Any) -> _Later:
    """`fn(*args)` as a task on `client`'s cluster, queued behind the E-step's tasks (the
    night being learned waits for those); computed here where there is no cluster."""
    if client is None:
        value = fn(*args)
        return lambda: value
    return client.submit(fn, *args, pure=False, priority=-1).result


@dataclass
class _Learned:
    """A night learned, its version not yet written: what writing it needs, and its map
    check (`version_check`) to wait for."""

    night: str
    version: int
    rows: list[tuple[str, str, str]]
    robots: int
    traces: list[Trace]
    result: NightResult
    health: list[dict]
    check: _Later


def _learn_nights(
    con: duckdb.DuckDBPyConnection, site: str, topomap: TopoMap, workspace: Path, settings: LearnSettings,
    client: Any, outcome: NightlyOutcome, progress: Progress,
) -> list[_Later]:
    """Learn every ready night in order, each from the last, and write and commit its
    version; each version's report, to wait for. On a cluster a version's map check is a
    task beside the next nights' learning (which needs only the version's state,
    `as_saved`), and the version is written once its check is back (a run killed before
    then learns those nights again, to the same numbers); its report is a task too."""
    runner = None
    if client is not None:
        from pipeline.fleet.cluster import DaskRunner  # noqa: PLC0415 (dask is slow to import)

        runner = DaskRunner(client)
    # versions learned but not yet written: as many as the cluster has cores, each one's
    # check running there while the next nights are learned; a check with nothing to run
    # beside it (a single night's) runs here, on all of this machine's cores
    pending: deque[_Learned] = deque()
    depth = 0 if client is None else sum(client.nthreads().values())
    nights = ledger.ready_nights(con, site)
    reports: list[_Later] = []
    for k, night in enumerate(nights):
        if pending:
            last, before = pending[-1].version, as_saved(pending[-1].result.state)
        else:
            last, previous_dir = ledger.last_version(con, site)
            before = read_state(previous_dir / "state.json") if previous_dir else None
        rows = ledger.night_logs(con, site, night)
        traces = night_traces([(r, p) for r, p, _ in rows], settings.bridge_steps)
        if not traces:
            ledger.mark_empty(con, site, night)
            continue
        version = last + 1
        progress(f"night {night}: learning version {version} from {len(rows)} log(s) of {len(traces)} robot(s)")
        result = learn_night(topomap, traces, before, settings, runner, progress=progress)
        progress(
            f"night {night}: version {version} learned from {result.steps} steps"
            + (f", {result.dropped} unexplained step(s) left out" if result.dropped else "")
        )
        flat = [t for robot_traces in traces.values() for t in robot_traces]
        there = client if pending or k < len(nights) - 1 else None
        check_settings = settings if there is None else replace(settings, workers=1)  # a task a core
        learned = _Learned(
            night, version, rows, len(traces), flat, result, health_rows(site, version, night, result.counts, before),
            _later(there, version_check, result, flat, check_settings),
        )
        pending.append(learned)
        while len(pending) > depth:
            reports.append(_commit(con, site, workspace, settings, pending.popleft(), outcome, client))
    while pending:
        reports.append(_commit(con, site, workspace, settings, pending.popleft(), outcome, client))
    return reports


def _commit(
    con: duckdb.DuckDBPyConnection, site: str, workspace: Path, settings: LearnSettings, done: _Learned,
    outcome: NightlyOutcome, client: Any,
) -> _Later:
    """Write a learned night's version in place, once its map check is back, and record
    it; its report (`version_report`), to wait for."""
    check = done.check()
    target = write_version(
        version_dir(workspace, site, done.version, done.night), site, done.version, done.night, done.result,
        done.health, settings, traces=done.traces, check=check,
    )
    crash_point("written")
    ledger.record_version(
        con, site, done.version, done.night, target, [d for _, _, d in done.rows], done.robots, done.result.steps,
        done.result.pomdp.n_states, done.result.seconds,
    )
    crash_point("committed")
    outcome.versions.append((done.version, done.night, target))
    outcome.checks.append(check_summary(check))
    outcome.health += done.health
    return _later(client, version_report, target)


def nightly(
    fleet_dir: Path,
    site: str,
    map_path: Path | None = None,
    workspace: Path | None = None,
    catalog: Path = DEFAULT_CATALOG,
    scheduler: str | None = None,
    workers: int | None = None,
    settings: LearnSettings | None = None,
    progress: Progress | None = None,
    wait: bool = False,
    distributed: bool = True,
    timings: dict[str, float] | None = None,
) -> NightlyOutcome:
    """Run the site's nightly batch over a fleet directory; `timings` (if given) gets the
    seconds of its phases: register, cluster (starting Dask), prepare (ingest and
    discretise), learn (the nights, their map checks and versions; without a cluster their
    reports too), report (the reports still running on the cluster)."""
    timings = {} if timings is None else timings
    clock = time.perf_counter()
    say = progress or (lambda _: None)
    fleet_dir, catalog = fleet_dir.resolve(), catalog.resolve()  # the catalog outlives the working directory
    map_path = map_path or fleet_dir / "map.yaml"
    topomap = load_map(map_path)
    workspace = (workspace or catalog.parent / "nightly").resolve()
    if workspace.is_relative_to(fleet_dir) or fleet_dir.is_relative_to(workspace):
        raise GrowbwError(
            f"{workspace}: the workspace and the fleet {fleet_dir} must not contain each other "
            "(derived data would be taken for logs); pass --out or --catalog elsewhere"
        )
    settings = settings or LearnSettings()
    outcome = NightlyOutcome()
    with catalog_lock(catalog, wait, say):
        logs = discover(fleet_dir)
        with contextlib.ExitStack() as stack:
            con = stack.enter_context(BriefConnection(catalog, say))  # held only while it writes
            con.execute(ledger.LEDGER_SCHEMA)
            outcome.new_logs = ledger.register_logs(con, site, logs)
            timings["register"], clock = time.perf_counter() - clock, time.perf_counter()
            crash_point("registered")
            if ledger.pending_logs(con, site):
                client = None
                if distributed:
                    from pipeline.fleet.cluster import dask_client  # noqa: PLC0415

                    client = stack.enter_context(dask_client(scheduler, workers, say))
                timings["cluster"], clock = time.perf_counter() - clock, time.perf_counter()
                _prepare_logs(con, site, workspace, client, outcome, say)
                timings["prepare"], clock = time.perf_counter() - clock, time.perf_counter()
                reports = _learn_nights(con, site, topomap, workspace, settings, client, outcome, say)
                timings["learn"], clock = time.perf_counter() - clock, time.perf_counter()
                outcome.lengths = [report() for report in reports]
                timings["report"] = time.perf_counter() - clock
        if outcome.versions:
            try:
                register_runs(catalog, [workspace / site], say=say)
            except CatalogBusy as err:
                say(f"warning: {err}; the versions are queued in {queue_runs(catalog, [workspace / site])}")
    return outcome


def version_report(directory: Path) -> str:
    """Write a version's report (pictures, report.html, map.mcap); its lengths in a line."""
    from stages.report import report_run  # noqa: PLC0415 (matplotlib only when a version was learned)

    report_run(directory)
    rows = read_table("corridors", directory / "corridors.parquet").to_pylist()
    lengths = ", ".join(f"{r['corridor']} {r['learned_length_m']} m ({r['probability']:.2f})" for r in rows)
    return f"  lengths: {lengths}\n  report: {directory / 'report.html'}"
