"""Stage `nightly`: every robot of a site, every night: `FLEET/<robot>/<night>/<log>`.

Incremental and idempotent. The catalog (a DuckDB file) records every log by its content
hash (`fleet_logs`); a new log is ingested and discretised (a task per log, on Dask), a
known one skipped. Then each night with new logs, in order, is learned (`pipeline.fleet.learner`:
the site's distance model shared, each robot's sensor and actuator models its own),
starting from the last night's model, and written as a new model version
(`WORKSPACE/<site>/versions/<n>-<night>/`); old versions stay, and `fleet_versions` lists
them. A second run after a successful one finds nothing new and changes nothing.

Faults. A log that cannot be read is recorded failed with its one-line error and the
others go on. Every step is committed on its own: a log's row once its tables are
written, a version once its directory is in place (written aside, then renamed); the
catalog transaction that marks a version's logs learned is the only place that counts
them, so a run killed at any point (kill -9) and started again finishes the work with
nothing lost and nothing counted twice. Two runs on one catalog at once: the second
refuses with a clear message (or, with `wait`, waits its turn).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa

from pipeline.results.catalog import DEFAULT_CATALOG, connect_catalog, register_runs
from pipeline.errors import GrowbwError, LogError
from pipeline.results.export import write_model_json
from pipeline.fleet.learner import FleetState, NightResult, Runner, learn_night, night_estimates, read_state, write_state
from pipeline.learn.grow_bw import LearnSettings
from pipeline.hashing import tree_digest, tree_files, tree_stat
from pipeline.model.params import ModelParams
from pipeline.results.learned import actuator_model_table, corridor_lengths_table, corridors_table, sensor_model_table
from pipeline.check import CheckSettings, check_map, map_issues_table
from pipeline.tables import atomic_replace, make_table, temporary_dir_beside, write_table
from pipeline.model.topomap import TopoMap, load_map
from pipeline.model.traces import Trace, read_reports
from stages.discretise import discretise_if_needed
from stages.ingest import ingest_log

__all__ = ["FleetLog", "NightlyOutcome", "discover", "process_log", "nightly"]

Progress = Callable[[str], None]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS fleet_logs (
    site VARCHAR, source_digest VARCHAR, path VARCHAR, robot VARCHAR, night VARCHAR,
    status VARCHAR, log_id VARCHAR, reports VARCHAR, error VARCHAR, version INTEGER,
    stat VARCHAR,
    PRIMARY KEY (site, source_digest));
CREATE TABLE IF NOT EXISTS fleet_versions (
    site VARCHAR, version INTEGER, night VARCHAR, directory VARCHAR, logs INTEGER,
    robots INTEGER, steps BIGINT, states BIGINT, seconds DOUBLE,
    PRIMARY KEY (site, version));
"""


@dataclass(frozen=True)
class FleetLog:
    """A log of the fleet: which robot, which night, where."""

    robot: str
    night: str
    path: Path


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


def _die_if_asked(point: str) -> None:
    """Fault injection for the crash tests: GROWBW_KILL_AT=<point> kills this process."""
    if os.environ.get("GROWBW_KILL_AT") == point:
        os.kill(os.getpid(), signal.SIGKILL)


def process_log(path: str, work_dir: str) -> dict:
    """A task: ingest and discretise one log; its reports table, or its one-line error."""
    try:
        ingested = ingest_log(Path(path), Path(work_dir))
        reports = discretise_if_needed(ingested.directory, ingested.log_id)
        return {"status": "ready", "log_id": ingested.log_id, "reports": str(reports), "error": None}
    except (LogError, GrowbwError) as err:
        return {"status": "failed", "log_id": None, "reports": None, "error": str(err)}


@contextlib.contextmanager
def catalog_lock(catalog: Path, wait: bool, progress: Progress) -> Iterator[None]:
    """One nightly run per catalog: a lock file beside it."""
    catalog.parent.mkdir(parents=True, exist_ok=True)
    path = catalog.with_name(catalog.name + ".nightly.lock")
    with path.open("a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            if not wait:
                raise GrowbwError(
                    f"{catalog}: another nightly run is working on this catalog ({holder}); "
                    "try again later, or pass --wait"
                ) from None
            progress(f"{catalog}: waiting for the nightly run of {holder}")
            fcntl.flock(f, fcntl.LOCK_EX)
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@dataclass
class NightlyOutcome:
    """What a nightly run did."""

    new_logs: int = 0
    failed: list[str] = field(default_factory=list)
    versions: list[tuple[int, str, Path]] = field(default_factory=list)
    health: list[dict] = field(default_factory=list)

    def summary(self) -> str:
        lines = []
        if not self.new_logs and not self.versions:
            lines.append("nothing new: every log is already learned")
        else:
            lines.append(f"{self.new_logs} new log(s), {len(self.failed)} failed, {len(self.versions)} new model version(s)")
        lines += [f"failed: {e}" for e in self.failed]
        lines += [f"version {v} (night {night}) -> {d}" for v, night, d in self.versions]
        lines += [
            f"health: robot {h['robot']} on night {h['night']}: sensor model {h['sensor_from_fleet']:.2f} from the fleet's"
            " -- FLAGGED, check its sensors" for h in self.health if h["flagged"]
        ]
        return "\n".join(lines)


def _register(con: duckdb.DuckDBPyConnection, site: str, logs: Sequence[FleetLog]) -> int:
    """Record logs not seen before (by content); their count. A log whose path, sizes and
    times are as recorded is known without reading it."""
    seen = set(con.execute("SELECT path, stat FROM fleet_logs WHERE site = ?", [site]).fetchall())
    new = 0
    for log in logs:
        stat = tree_stat(log.path)
        if (str(log.path), stat) in seen:
            continue
        digest = tree_digest(log.path)
        known = con.execute("SELECT 1 FROM fleet_logs WHERE site = ? AND source_digest = ?", [site, digest]).fetchone()
        if known is None:
            con.execute(
                "INSERT INTO fleet_logs VALUES (?, ?, ?, ?, ?, 'new', NULL, NULL, NULL, NULL, ?)",
                [site, digest, str(log.path), log.robot, log.night, stat],
            )
            new += 1
    return new


def _prepare_logs(
    con: duckdb.DuckDBPyConnection, site: str, workspace: Path, client, outcome: NightlyOutcome, progress: Progress
) -> None:
    """Ingest and discretise every new log, a task each; record each as it finishes."""
    rows = con.execute(
        "SELECT source_digest, path FROM fleet_logs WHERE site = ? AND status = 'new' ORDER BY night, robot, path", [site]
    ).fetchall()
    if not rows:
        return
    work = lambda digest: str(workspace / "logs" / digest.split(":")[-1][:16])  # noqa: E731
    if client is None:
        results = ((digest, process_log(path, work(digest))) for digest, path in rows)
    else:
        from dask.distributed import as_completed

        # the biggest logs first, so that no worker is left with a long one at the end
        by_size = sorted(rows, key=lambda row: sum(f.stat().st_size for f in tree_files(Path(row[1]))), reverse=True)
        futures = {client.submit(process_log, path, work(digest), pure=False): digest for digest, path in by_size}
        results = ((futures[f], f.result()) for f in as_completed(futures))
    for k, (digest, r) in enumerate(results, start=1):
        con.execute(
            "UPDATE fleet_logs SET status = ?, log_id = ?, reports = ?, error = ? WHERE site = ? AND source_digest = ?",
            [r["status"], r["log_id"], r["reports"], r["error"], site, digest],
        )
        if r["error"]:
            outcome.failed.append(r["error"])
        progress(f"log {k} of {len(rows)}: {r['status']}")
        _die_if_asked(f"prepared:{k}")


def _traces(rows: Sequence[tuple[str, str]]) -> dict[str, list[Trace]]:
    """Each robot's usable pieces of its logs of a night."""
    out: dict[str, list[Trace]] = {}
    for robot, reports in rows:
        for trace in read_reports(Path(reports)):
            out.setdefault(robot, []).extend(trace.usable_pieces())
    return out


def _distance(a: np.ndarray, b: np.ndarray, weight: np.ndarray) -> float:
    """How far two models are: per virtual sensor (or action), the total variation distance
    of their rows, weighted by how often the row was observed; the largest of these, so
    that one failing sensor is not averaged away by the others. Shapes (k, rows, reports)
    (a sensor model) or (k, outcomes) (an actuator model)."""
    tv = 0.5 * np.abs(a - b).sum(axis=-1)
    if tv.ndim == 1:
        return float((tv * weight).sum() / max(weight.sum(), 1e-12))
    per = (tv * weight).sum(axis=-1) / np.maximum(weight.sum(axis=-1), 1e-12)
    return float(per.max())


def _health(
    site: str, version: int, night: str, result: NightResult, before: FleetState | None
) -> list[dict]:
    """How far each robot's models moved tonight, and how far they are from the fleet's.

    Tonight's models come from tonight's counts alone (`night_estimates`). A robot's
    distance from the fleet is its distance to the nearest other robot (one failing robot
    then stands out, and does not drag the healthy ones with it, as a fleet mean would);
    it is flagged when that is more than 0.15 and more than 2.5 times the typical
    robot's (a failing sonar)."""
    tonight = night_estimates(result.counts)
    rows = []
    for robot, (sensor, actuator) in tonight.items():
        counts = result.counts[robot]
        ws, wa = counts.sensor.sum(axis=-1), counts.actuator.sum(axis=-1)
        others = [v for r, v in tonight.items() if r != robot]
        old = before.params if before is not None and robot in before.params.sensor else None
        rows.append({
            "site": site, "version": version, "night": night, "robot": robot, "steps": int(counts.steps),
            "sensor_moved": _distance(sensor, old.sensor[robot], ws) if old else 0.0,
            "actuator_moved": _distance(actuator, old.actuator[robot], wa) if old else 0.0,
            "sensor_from_fleet": min((_distance(sensor, o[0], ws) for o in others), default=0.0),
            "actuator_from_fleet": min((_distance(actuator, o[1], wa) for o in others), default=0.0),
        })
    spread = [r["sensor_from_fleet"] for r in rows]
    for k, r in enumerate(rows):
        others = spread[:k] + spread[k + 1 :]
        typical = float(np.median(others)) if others else 0.0
        r["flagged"] = bool(len(rows) > 2 and r["sensor_from_fleet"] > max(0.15, 2.5 * typical))
    return rows


def _version_tables(
    site: str, version: int, night: str, result: NightResult, site_model: ModelParams, health: list[dict],
    settings: LearnSettings,
) -> dict[str, pa.Table]:
    """A version's tables: those of a learned run, robot models tagged with their robot."""
    run_id = f"{site}/v{version}"
    pomdp, params = result.pomdp, result.state.params
    tag = {"site": site, "version": version, "night": night}

    def per_robot(name: str, table_of: Callable[[ModelParams, str], pa.Table]) -> pa.Table:
        columns: dict[str, list] = {}
        for robot in sorted(result.counts):
            rows = table_of(params.for_robot(robot), run_id).to_pydict()
            n = len(rows["run_id"])
            for key, values in {**rows, **{k: [v] * n for k, v in {**tag, "robot": robot}.items()}}.items():
                columns.setdefault(key, []).extend(values)
        return make_table(name, columns)

    health_cols = {k: [h[k] for h in health] for k in ("site", "version", "night", "robot", "steps", "sensor_moved", "actuator_moved", "sensor_from_fleet", "actuator_from_fleet", "flagged")}
    return {
        "corridors": corridors_table(pomdp, site_model, settings, run_id),
        "corridor_lengths": corridor_lengths_table(pomdp, site_model, run_id),
        "robot_sensor_model": per_robot("robot_sensor_model", sensor_model_table),
        "robot_actuator_model": per_robot("robot_actuator_model", actuator_model_table),
        "fleet_health": make_table("fleet_health", {"run_id": [run_id] * len(health), **health_cols}),
    }


def _learn_nights(
    con: duckdb.DuckDBPyConnection, site: str, topomap: TopoMap, workspace: Path, settings: LearnSettings,
    runner: Runner, outcome: NightlyOutcome, progress: Progress,
) -> None:
    nights = [n for (n,) in con.execute(
        "SELECT DISTINCT night FROM fleet_logs WHERE site = ? AND status = 'ready' ORDER BY night", [site]).fetchall()]
    for night in nights:
        last = con.execute("SELECT max(version) FROM fleet_versions WHERE site = ?", [site]).fetchone()[0] or 0
        previous_dir = con.execute("SELECT directory FROM fleet_versions WHERE site = ? AND version = ?", [site, last]).fetchone()
        before = read_state(Path(previous_dir[0]) / "state.json") if previous_dir else None
        rows = con.execute(
            "SELECT robot, reports, source_digest FROM fleet_logs WHERE site = ? AND status = 'ready' AND night = ? ORDER BY robot, path",
            [site, night]).fetchall()
        traces = _traces([(r, p) for r, p, _ in rows])
        if not traces:
            con.execute("UPDATE fleet_logs SET status = 'empty' WHERE site = ? AND status = 'ready' AND night = ?", [site, night])
            continue
        version = last + 1
        progress(f"night {night}: learning version {version} from {len(rows)} log(s) of {len(traces)} robot(s)")
        result = learn_night(topomap, traces, before, settings, runner, progress=progress)
        health = _health(site, version, night, result, before)
        target = workspace / site / "versions" / f"{version:04d}-{night}"
        scratch = temporary_dir_beside(target)
        try:
            built = scratch / target.name
            built.mkdir()
            write_state(built / "state.json", result.state)
            site_model = result.state.params.site_model(sorted(result.counts))
            for name, table in _version_tables(site, version, night, result, site_model, health, settings).items():
                write_table(table, built / f"{name}.parquet")
            write_model_json(built / "model.json", result.pomdp, site_model)
            # the map check per version: a fleet whose building changed should notice
            logs = [t for robot_traces in traces.values() for t in robot_traces]
            check = check_map(result.pomdp, site_model, logs, settings, CheckSettings(budget_seconds=result.seconds))
            write_table(map_issues_table(check, f"{site}/v{version}"), built / "map_issues.parquet")
            atomic_replace(built, target, scratch)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
        _die_if_asked("written")
        digests = [d for _, _, d in rows]
        con.execute("BEGIN TRANSACTION")
        con.execute(
            "INSERT INTO fleet_versions VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [site, version, night, str(target), len(rows), len(traces), result.steps, result.pomdp.n_states, result.seconds])
        con.executemany(
            "UPDATE fleet_logs SET status = 'learned', version = ? WHERE site = ? AND source_digest = ?",
            [[version, site, d] for d in digests])
        con.execute("COMMIT")
        _die_if_asked("committed")
        outcome.versions.append((version, night, target))
        outcome.health += health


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
) -> NightlyOutcome:
    """Run the site's nightly batch over a fleet directory."""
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
            con = stack.enter_context(connect_catalog(catalog))
            con.execute(_SCHEMA)
            outcome.new_logs = _register(con, site, logs)
            _die_if_asked("registered")
            pending = con.execute(
                "SELECT count(*) FROM fleet_logs WHERE site = ? AND status IN ('new', 'ready')", [site]).fetchone()[0]
            if pending:
                client = None
                if distributed:
                    from pipeline.fleet.cluster import DaskRunner, dask_client

                    client = stack.enter_context(dask_client(scheduler, workers))
                _prepare_logs(con, site, workspace, client, outcome, say)
                runner = DaskRunner(client) if client is not None else None
                _learn_nights(con, site, topomap, workspace, settings, runner, outcome, say)
        if outcome.versions:
            register_runs(catalog, [workspace / site])
    return outcome
