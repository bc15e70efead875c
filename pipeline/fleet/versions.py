"""A night's model version on disk: `WORKSPACE/<site>/versions/<n>-<night>/` with the
fleet state (`state.json`, tomorrow's starting point), the tables of a learned run (the
site's lengths; each robot's sensor and actuator models tagged with it; fleet health) and
the site's mean model as `model.json`. Written aside, then renamed into place."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from pipeline.check import CheckResult, CheckSettings, check_map, map_issues_table
from pipeline.check.budget import check_budget, learning_work
from pipeline.fleet.learner import NightResult
from pipeline.learn.grow_bw import transition_iterations
from pipeline.fleet.state import write_state
from pipeline.learn.evidence import bridged_pieces
from pipeline.learn.grow_bw import LearnSettings
from pipeline.model.params import ModelParams
from pipeline.model.traces import Trace, read_reports
from pipeline.results.export import write_model_json
from pipeline.results.fine_lengths import fine_lengths, measured_traversals
from pipeline.results.rundir import write_stamp
from pipeline.results.learned import (
    actuator_model_table,
    corridor_lengths_table,
    corridors_table,
    sensor_model_table,
)
from pipeline.tables import (
    atomic_replace,
    make_table,
    temporary_dir_beside,
    write_table,
)

__all__ = ["HEALTH_COLUMNS", "night_traces", "version_check", "version_dir", "version_tables", "write_version"]

HEALTH_COLUMNS = (
    "site", "version", "night", "robot", "steps", "unexplained_steps", "sensor_moved", "actuator_moved",
    "sensor_from_fleet", "actuator_from_fleet", "flagged",
)


def night_traces(rows: Sequence[tuple[str, str]], bridge_steps: int = LearnSettings().bridge_steps) -> dict[str, list[Trace]]:
    """Each robot's pieces of its logs of a night, from (robot, reports table) rows, short
    off-map stretches bridged as `growbw learn` bridges them (`pipeline.learn.evidence`)."""
    out: dict[str, list[Trace]] = {}
    for robot, reports in rows:
        for trace in read_reports(Path(reports)):
            out.setdefault(robot, []).extend(bridged_pieces(trace, bridge_steps))
    return out


def version_dir(workspace: Path, site: str, version: int, night: str) -> Path:
    return workspace / site / "versions" / f"{version:04d}-{night}"


def version_tables(
    site: str, version: int, night: str, result: NightResult, site_model: ModelParams,
    health: Sequence[Mapping[str, Any]], settings: LearnSettings, traces: Sequence[Trace] = (),
) -> dict[str, pa.Table]:
    """A version's tables: those of a learned run, robot models tagged with their robot;
    the lengths finer than a metre measured over the night's `traces`."""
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

    health_cols = {k: [h[k] for h in health] for k in HEALTH_COLUMNS}
    fine = fine_lengths(pomdp, site_model.lengths, measured_traversals(pomdp, site_model, traces))
    return {
        "corridors": corridors_table(pomdp, site_model, settings, run_id, fine),
        "corridor_lengths": corridor_lengths_table(pomdp, site_model, run_id),
        "robot_sensor_model": per_robot("robot_sensor_model", sensor_model_table),
        "robot_actuator_model": per_robot("robot_actuator_model", actuator_model_table),
        "fleet_health": make_table("fleet_health", {"run_id": [run_id] * len(health), **health_cols}),
    }


def version_check(result: NightResult, traces: Sequence[Trace], settings: LearnSettings) -> CheckResult:
    """The map check of a night's version over the night's `traces` (a fleet whose building
    changed should notice): given the night's learning work, at
    least the check's floor (`check_budget`: without it, a night's warm-started learning
    is too little work to find a re-headed corridor, measured on the hospital's fleet). Its
    findings do not depend on `settings.workers` (`pipeline.check.budget`), so it may run
    wherever a core is free, beside the next night's learning."""
    site_model = result.state.params.site_model(sorted(result.counts))
    steps = sum(len(t) for t in traces)
    budget = check_budget(learning_work(transition_iterations(result.rounds), steps))
    return check_map(result.pomdp, site_model, traces, settings, CheckSettings(budget_work=budget))


def write_version(
    target: Path, site: str, version: int, night: str, result: NightResult,
    health: Sequence[Mapping[str, Any]], settings: LearnSettings, traces: Sequence[Trace] = (),
    check: CheckResult | None = None,
) -> Path:
    """The version's directory, built beside `target` and renamed into place, with its
    map check's findings (`version_check`) where given; the lengths finer than a metre
    measured over the night's `traces`."""
    scratch = temporary_dir_beside(target)
    try:
        built = scratch / target.name
        built.mkdir()
        write_state(built / "state.json", result.state)
        site_model = result.state.params.site_model(sorted(result.counts))
        for name, table in version_tables(site, version, night, result, site_model, health, settings, traces).items():
            write_table(table, built / f"{name}.parquet")
        write_model_json(built / "model.json", result.pomdp, site_model)
        if check is not None:
            write_table(map_issues_table(check, f"{site}/v{version}"), built / "map_issues.parquet")
        write_stamp(built, f"{site}/v{version}")  # a version is a run: complete once renamed in place
        atomic_replace(built, target, scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return target
