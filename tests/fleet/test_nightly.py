"""The nightly fleet batch: incremental, idempotent, crash-safe, one run per catalog."""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

import duckdb
import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.fleet.tasks import bundles
from pipeline.model.traces import Trace
from stages.simulate import simulate_log
from tests.helpers import EXAMPLES

MAP = EXAMPLES / "koenig96" / "map.yaml"
TRUTH = EXAMPLES / "koenig96" / "truth.csv"
NIGHTS = ("2026-12-01", "2026-12-02")


@pytest.fixture(scope="module")
def fleet_logs(tmp_path_factory) -> Path:
    """Two robots, two nights each, of the koenig96 building (sonar)."""
    root = tmp_path_factory.mktemp("fleet") / "F"
    shutil.copy(MAP, root.parent / "map.yaml")
    for r, robot in enumerate(("r1", "r2")):
        for n, night in enumerate(NIGHTS):
            simulate_log(MAP, TRUTH, root / robot / night / "run.mcap", 10 * r + n, 1, "sonar", "mcap", robot_seed=r)
    (root / "map.yaml").write_text(MAP.read_text())
    return root


@pytest.fixture(scope="module")
def reference(fleet_logs, tmp_path_factory) -> dict:
    """The state after one uninterrupted run."""
    tmp = tmp_path_factory.mktemp("reference")
    assert run_cli(fleet_logs, tmp).returncode == 0
    return state(tmp)


@pytest.fixture
def fleet(fleet_logs, tmp_path) -> Path:
    copy = tmp_path / "F"
    shutil.copytree(fleet_logs, copy)
    return copy


def run_cli(fleet: Path, tmp: Path, *extra: str, env: dict | None = None, local: bool = True) -> subprocess.CompletedProcess:
    """`growbw nightly` in a process of its own (so that it can be killed); with `local`,
    every task in that process, else on a local Dask cluster of two workers."""
    cmd = [sys.executable, "-m", "stages.cli", "nightly", str(fleet), "--site", "k96", "--out", str(tmp / "ws"),
           "--catalog", str(tmp / "cat.duckdb"), *(["--local"] if local else ["--workers", "2"]), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **(env or {})}, timeout=600)


def state(tmp: Path) -> dict:
    with duckdb.connect(str(tmp / "cat.duckdb"), read_only=True) as con:
        logs = con.execute("SELECT robot, night, status, version FROM fleet_logs ORDER BY night, robot").fetchall()
        versions = con.execute("SELECT version, night, logs, steps FROM fleet_versions ORDER BY version").fetchall()
    tables = {}
    for d in sorted((tmp / "ws" / "k96" / "versions").iterdir()):
        if not d.name.startswith("."):
            tables[d.name] = {name: pq.read_table(d / f"{name}.parquet").to_pylist() for name in ("corridor_lengths", "map_issues")}
    return {"logs": logs, "versions": versions, "tables": tables}


def test_two_nights_become_two_versions_and_a_rerun_changes_nothing(fleet, tmp_path, reference):
    first = run_cli(fleet, tmp_path)
    assert first.returncode == 0, first.stderr
    assert "4 new log(s), 0 failed, 2 new model version(s)" in first.stdout
    assert first.stdout.count("\n  map check: ") == 2  # each version's, under its line
    done = state(tmp_path)
    assert done == reference  # deterministic
    assert [v[:3] for v in done["versions"]] == [(1, NIGHTS[0], 2), (2, NIGHTS[1], 2)]
    assert all(status == "learned" for _, _, status, _ in done["logs"])
    from tests.helpers import readme_queries

    with duckdb.connect(str(tmp_path / "cat.duckdb"), read_only=True) as con:
        answered = [con.execute(q.replace("'hospital'", "'k96'")).fetchall() for q in readme_queries("## A fleet, every night")]
    assert len(answered) >= 5 and sum(bool(rows) for rows in answered) >= len(answered) - 2
    from pipeline.results.export import load_model_json

    version = next((tmp_path / "ws" / "k96" / "versions").glob("0002-*"))
    site = load_model_json(version / "model.json").params  # the robots' models averaged
    with duckdb.connect() as con:
        (mean,) = con.execute(
            f"SELECT avg(probability) FROM '{version / 'robot_sensor_model.parquet'}' "
            "WHERE sensor = 'left' AND truth = 'wall' AND report = 'wall'").fetchone()
    from pipeline.model.params import Report, Sensor, SensorClass

    assert site.sensor[Sensor.LEFT, SensorClass.WALL, Report.WALL] == pytest.approx(mean)
    assert site.sensor.sum(axis=-1) == pytest.approx(1.0)
    checked = subprocess.run([sys.executable, "-m", "stages.cli", "check", str(version)], capture_output=True, text=True)
    assert checked.returncode == 2 and checked.stderr.strip().endswith("its findings are in its map_issues.parquet (the catalog's map_issues view)")
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "ws").rglob("*") if p.is_file()}
    again = run_cli(fleet, tmp_path)
    assert again.returncode == 0 and "nothing new" in again.stdout
    assert state(tmp_path) == done
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "ws").rglob("*") if p.is_file()} == mtimes


def test_a_new_night_warm_starts_from_the_last_version(fleet, tmp_path):
    assert run_cli(fleet, tmp_path).returncode == 0
    third = "2026-12-03"
    simulate_log(MAP, TRUTH, fleet / "r1" / third / "run.mcap", 77, 1, "sonar", "mcap", robot_seed=0)
    r = run_cli(fleet, tmp_path)
    assert r.returncode == 0 and "1 new log(s)" in r.stdout and "version 3" in r.stdout
    s = state(tmp_path)
    assert s["versions"][-1][:3] == (3, third, 1)
    import json

    v2 = json.loads(next((tmp_path / "ws" / "k96" / "versions").glob("0002-*/state.json")).read_text())
    v3 = json.loads(next((tmp_path / "ws" / "k96" / "versions").glob("0003-*/state.json")).read_text())
    group = next(iter(v2["posterior"]["lengths"]))
    # the posterior grows by the new night's counts: the history is not learned again
    assert sum(v3["posterior"]["lengths"][group]) > sum(v2["posterior"]["lengths"][group])


def test_a_failing_log_is_recorded_and_the_others_go_on(fleet, tmp_path):
    (fleet / "r2" / NIGHTS[0] / "broken.mcap").write_bytes(b"\x89MCAP0\r\n not really")
    r = run_cli(fleet, tmp_path)
    assert r.returncode == 2, r.stderr  # the rest is learned, but somebody should look
    assert "1 failed" in r.stdout and "broken.mcap" in r.stdout
    with duckdb.connect(str(tmp_path / "cat.duckdb"), read_only=True) as con:
        (error,) = con.execute("SELECT error FROM fleet_logs WHERE status = 'failed'").fetchone()
    assert "broken.mcap" in error and "\n" not in error
    assert len(state(tmp_path)["versions"]) == 2
    again = run_cli(fleet, tmp_path)  # recorded once, not failed again every night
    assert again.returncode == 0 and "nothing new" in again.stdout


def test_known_logs_are_not_read_again_and_paths_outlive_the_working_directory(fleet, tmp_path, monkeypatch):
    import pipeline.fleet.ledger as ledger
    import stages.nightly as stage

    monkeypatch.chdir(tmp_path)
    stage.nightly(Path("F"), "k96", catalog=Path("cat.duckdb"), distributed=False)
    with duckdb.connect(str(tmp_path / "cat.duckdb"), read_only=True) as con:
        paths = [Path(p) for row in con.execute("SELECT path, reports FROM fleet_logs").fetchall() for p in row]
        (directory,) = con.execute("SELECT directory FROM fleet_versions WHERE version = 2").fetchone()
    assert all(p.is_absolute() and p.exists() for p in [*paths, Path(directory)])
    assert Path(directory).is_relative_to(tmp_path / "nightly")

    def no_reading(path):
        raise AssertionError(f"{path} was read again")

    monkeypatch.setattr(ledger, "tree_digest", no_reading)
    monkeypatch.chdir(fleet / "r1")
    assert stage.nightly(fleet, "k96", catalog=tmp_path / "cat.duckdb", distributed=False).new_logs == 0
    monkeypatch.undo()
    os.utime(fleet / "r1" / NIGHTS[0] / "run.mcap")  # touched, not changed: read, and still known
    assert stage.nightly(fleet, "k96", catalog=tmp_path / "cat.duckdb", distributed=False).new_logs == 0


def test_a_workspace_inside_the_fleet_is_refused(fleet, tmp_path):
    r = run_cli(fleet, tmp_path, "--out", str(fleet / "derived"))
    assert r.returncode == 2
    assert r.stderr.strip().endswith("must not contain each other (derived data would be taken for logs); pass --out or --catalog elsewhere")


@pytest.mark.parametrize("point", ["registered", "prepared:2", "written", "committed"])
def test_killed_at_any_point_a_rerun_finishes_with_nothing_lost_or_counted_twice(fleet, tmp_path, point, reference):
    killed = run_cli(fleet, tmp_path, env={"GROWBW_KILL_AT": point})
    assert killed.returncode == -9, (killed.returncode, killed.stderr)
    again = run_cli(fleet, tmp_path)
    assert again.returncode == 0, again.stderr
    assert state(tmp_path) == reference


def test_killed_while_a_cluster_checks_the_versions_a_rerun_finishes_the_same(fleet, tmp_path, reference):
    """On a cluster a version is written once its check is back, after the next night was
    learned from its state in hand: killed before the first is written, the rerun learns
    both nights again, to the numbers of a run that read each state from disk."""
    killed = run_cli(fleet, tmp_path, env={"GROWBW_KILL_AT": "written"}, local=False)
    assert killed.returncode == -9, (killed.returncode, killed.stderr)
    again = run_cli(fleet, tmp_path, local=False)
    assert again.returncode == 0, again.stderr
    assert state(tmp_path) == reference


def test_a_second_run_on_the_same_catalog_refuses(fleet, tmp_path):
    lock = tmp_path / "cat.duckdb.nightly.lock"
    with lock.open("a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        f.write("pid 1 since noon\n")
        f.flush()
        r = run_cli(fleet, tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().endswith("another nightly run is working on this catalog (pid 1 since noon); try again later, or pass --wait")


def test_on_a_real_dask_cluster_with_two_workers(fleet, tmp_path, reference):
    from dask.distributed import Client, LocalCluster

    from stages.nightly import nightly

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        outcome = nightly(fleet, "k96", workspace=tmp_path / "ws", catalog=tmp_path / "cat.duckdb", scheduler=cluster.scheduler_address)
        with Client(cluster) as client:
            assert len(client.scheduler_info()["workers"]) == 2
    assert [v for v, _, _ in outcome.versions] == [1, 2]
    assert state(tmp_path)["tables"] == reference["tables"]


@given(st.dictionaries(st.sampled_from(("r1", "r2", "r3")), st.lists(st.integers(1, 50), max_size=12), min_size=1),
       st.integers(1, 120))
def test_bundles_keep_each_robots_traces_in_order(lengths: dict[str, list[int]], min_steps: int) -> None:
    """E-step tasks: every trace once, a robot's in order, each bundle but a robot's last
    at least `min_steps` long, no bundle mixing robots."""
    def trace(name: str, n: int) -> Trace:
        return Trace(name, np.zeros(n, dtype=np.int8), np.zeros((n, 3), dtype=np.int8))

    work = {robot: (robot, [trace(f"{robot}/{i}", n) for i, n in enumerate(ns)]) for robot, ns in lengths.items()}
    tasks = bundles(work, min_steps)
    for robot, (_, traces) in work.items():
        mine = [(params, bundle) for r, params, bundle in tasks if r == robot]
        assert all(params == robot for params, _ in mine)
        assert [t.name for _, b in mine for t in b] == [t.name for t in traces]
        assert all(sum(map(len, b)) >= min_steps for _, b in mine[:-1])
        assert all(b for _, b in mine)


def test_a_robot_whose_sonars_failed_is_flagged(tmp_path):
    """Fleet health: three robots drive the same night; one has lost its right-hand sonars
    (they never hear an echo). Its sensor model stands out from the fleet's; the others'
    do not."""
    fleet = tmp_path / "F"
    for r, dead in enumerate(((), (), (0, 1))):  # sonar_0, sonar_1: -90 and -50 degrees
        simulate_log(MAP, TRUTH, fleet / f"r{r}" / NIGHTS[0] / "run.mcap", 20 + r, 1, "sonar", "mcap",
                     robot_seed=r, dead_sonars=dead)
    (fleet / "map.yaml").write_text(MAP.read_text())
    done = run_cli(fleet, tmp_path)
    assert done.returncode == 0, done.stderr
    with duckdb.connect(str(tmp_path / "cat.duckdb"), read_only=True) as con:
        health = dict(con.execute("SELECT robot, flagged FROM fleet_health").fetchall())
        apart = dict(con.execute("SELECT robot, sensor_from_fleet FROM fleet_health").fetchall())
    assert health == {"r0": False, "r1": False, "r2": True}, apart
    assert "r2" in done.stdout and "FLAGGED" in done.stdout
