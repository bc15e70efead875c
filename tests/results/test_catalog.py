"""The DuckDB catalog: views over every registered run, for growbw query and plain duckdb.

The keys of CONTRACT section 6 hold whatever is registered, moved or deleted; a directory
without its stamp is no run; temporaries are never read; a busy catalog never loses a run.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import duckdb
import numpy as np
import pytest
from typer.testing import CliRunner

from pipeline.errors import GrowbwError
from pipeline.learn.grow_bw import LearnSettings
from pipeline.model.topomap import load_map
from pipeline.model.traces import traces_to_table
from pipeline.model.truth import load_truth
from pipeline.results.catalog import BriefConnection, pending_runs, register_runs
from pipeline.sim.sampling import sample_traces
from pipeline.tables import write_table
from stages.cli import app
from tests.helpers import EXAMPLES, readme_queries

K96 = EXAMPLES / "koenig96"
HOSPITAL = EXAMPLES / "hospital"


def cli(*args: str, env: dict | None = None, input: str | None = None):
    return CliRunner().invoke(app, list(args), env=env, input=input)


def sampled_reports(building, path, seed, coverage=1):
    topomap = load_map(building / "map.yaml")
    truth = load_truth(building / "truth.csv", topomap)
    traces = [s.trace for s in sample_traces(topomap, truth, np.random.default_rng(seed), coverage=coverage, name=f"night{seed}")]
    return write_table(traces_to_table(traces), path)


@pytest.fixture(scope="module")
def hospital_runs(tmp_path_factory):
    """Two learned and evaluated runs of the example building, in a catalog of their own."""
    root = tmp_path_factory.mktemp("runs")
    catalog = root / "catalog.duckdb"
    for seed in (1, 2):
        reports = sampled_reports(HOSPITAL, root / f"r{seed}.parquet", seed, coverage=2)
        r = cli("learn", str(reports), "--map", str(HOSPITAL / "map.yaml"), "--out", str(root / f"run{seed}"), "--catalog", str(catalog))
        assert r.exit_code == 0, r.output
        r = cli("evaluate", str(root / f"run{seed}"), "--truth", str(HOSPITAL / "truth.csv"), "--tolerance-m", "1", "--catalog", str(catalog))
        assert r.exit_code == 0, r.output
    return root, catalog


@pytest.fixture(scope="module")
def k96_reports(tmp_path_factory):
    return sampled_reports(K96, tmp_path_factory.mktemp("k96") / "r.parquet", 3)


def test_the_plain_duckdb_client_sees_every_run(hospital_runs):
    _, catalog = hospital_runs
    with duckdb.connect(str(catalog), read_only=True) as con:
        assert con.execute("select count(*) from runs").fetchone()[0] == 2
        assert con.execute("select count(distinct run_id) from corridors").fetchone()[0] == 2
        assert con.execute("select count(*) from metrics").fetchone()[0] == 2
        views = {r[0] for r in con.execute("select view_name from duckdb_views() where not internal").fetchall()}
        rows = con.execute(
            "select r.run_id, c.learned_length_m from corridors c join runs r using (run_id) "
            "where c.corridor = 'b5' order by r.first_t_ns"
        ).fetchall()
    assert {"runs", "corridors", "corridor_lengths", "sensor_model", "actuator_model", "metrics", "posteriors", "usage", "rounds"} <= views
    assert len(rows) == 2


def test_growbw_query_on_the_catalog_and_on_a_tree(hospital_runs):
    root, catalog = hospital_runs
    r = cli("query", str(catalog), "select count(*) as n from posteriors")
    assert r.exit_code == 0, r.output
    assert int(r.output.split()[1]) > 200
    r = cli("query", str(root), "select count(distinct run_id) as runs from corridors")
    assert r.output.split() == ["runs", "2"]


def test_the_readme_s_queries_return_rows(hospital_runs):
    _, catalog = hospital_runs
    queries = readme_queries("### Asking questions")
    assert len(queries) >= 8
    with duckdb.connect(str(catalog), read_only=True) as con:
        empty = [q for q in queries if not con.execute(q).fetchall()]
    assert empty == []


def test_a_file_that_is_not_a_catalog(tmp_path):
    bad = tmp_path / "x.duckdb"
    bad.write_text("not a database")
    with pytest.raises(GrowbwError, match="x.duckdb: cannot open the catalog"):
        register_runs(bad, [tmp_path])


def test_a_table_is_not_a_catalog(hospital_runs):
    root, _ = hospital_runs
    r = cli("query", str(root / "run1" / "corridors.parquet"), "select 1")
    assert r.exit_code == 2 and "corridors.parquet: a table, not a run directory or a catalog" in r.output


def check_keys(con) -> None:
    """CONTRACT section 6: the keys hold and a join on run_id multiplies nothing."""
    for table, key in (("runs", "run_id"), ("corridors", "run_id, corridor"), ("posteriors", "run_id, log_id, step"),
                       ("corridor_lengths", "run_id, corridor, length_m"), ("metrics", "run_id")):
        dupes = con.execute(f"select {key}, count(*) from {table} group by all having count(*) > 1").fetchall()
        assert dupes == [], (table, dupes[:3])
    joined = con.execute("select count(*) from corridors join runs using (run_id)").fetchone()[0]
    assert joined == con.execute("select count(*) from corridors where run_id in (select run_id from runs)").fetchone()[0]
    lengths = con.execute("select corridor, run_id, sum(probability) from corridor_lengths group by all").fetchall()
    assert all(abs(p - 1.0) < 1e-6 for *_, p in lengths)


def counts(catalog):
    with duckdb.connect(str(catalog), read_only=True) as con:
        check_keys(con)
        return con.execute("select (select count(*) from runs), (select count(*) from corridors)").fetchone()


def test_the_keys_hold_registered_twice_relearn_killed_and_removed(tmp_path, k96_reports, monkeypatch):
    import stages.learn as stage

    catalog, a, b = tmp_path / "cat.duckdb", tmp_path / "a", tmp_path / "b"
    for out in (a, b):  # the same run learned into two directories
        r = cli("learn", str(k96_reports), "--map", str(K96 / "map.yaml"), "--out", str(out), "--catalog", str(catalog))
        assert r.exit_code == 0, r.output
    assert (a / "run_id").read_text() == (b / "run_id").read_text()
    assert counts(catalog) == (1, 21)
    with duckdb.connect(str(catalog), read_only=True) as con:
        assert con.execute("select run_dir from growbw_complete_runs").fetchall() == [(str(b),)]  # written last
    os.utime(a / "run_id", (time.time() + 5, time.time() + 5))
    with duckdb.connect(str(catalog), read_only=True) as con:
        assert con.execute("select run_dir from growbw_complete_runs").fetchall() == [(str(a),)]
    assert cli("query", str(tmp_path), "select count(*) as n from corridors").output.split() == ["n", "21"]

    # a re-learn of `a` with other settings, killed after its first new table
    real, written = stage.write_table, []

    def dies_after_one(table, path, *args, **kwargs):
        if written:
            raise KeyboardInterrupt
        written.append(path)
        return real(table, path, *args, **kwargs)

    monkeypatch.setattr(stage, "write_table", dies_after_one)
    with pytest.raises(KeyboardInterrupt):
        stage.learn_reports([k96_reports], K96 / "map.yaml", a, LearnSettings(iterations=1))
    monkeypatch.undo()
    assert written == [a / "corridors.parquet"] and not (a / "run_id").exists()
    assert counts(catalog) == (1, 21)  # b's copy, never a mix
    with duckdb.connect(str(catalog), read_only=True) as con:
        assert con.execute("select run_dir from growbw_complete_runs").fetchall() == [(str(b),)]
    r = cli("query", str(a), "select count(*) as n from corridors")
    assert r.exit_code == 0 and r.stdout.split() == ["n", "0"]
    assert "not a complete run" in r.stderr
    for command in (["evaluate", str(a), "--truth", str(K96 / "truth.csv")], ["plot", str(a)]):
        r = cli(*command, "--catalog", str(catalog)) if command[0] == "evaluate" else cli(*command)
        assert r.exit_code == 2 and "not a complete run: no run_id stamp" in r.output, r.output

    shutil.rmtree(b)  # removed: drops out, no query fails (no re-registration needed)
    assert counts(catalog) == (0, 0)
    r = cli("query", str(catalog), "select count(*) as n from posteriors")
    assert r.exit_code == 0 and r.output.split() == ["n", "0"]


def test_runs_inside_runs_count_once(hospital_runs, tmp_path):
    root, _ = hospital_runs
    tree = tmp_path / "tree"
    shutil.copytree(root / "run1", tree / "a")
    shutil.copytree(root / "run2", tree / "a" / "nested")
    shutil.copytree(root / "run2", tree / "b")
    catalog = tmp_path / "cat.duckdb"
    register_runs(catalog, [tree / "a", tree / "a" / "nested", tree / "b"])
    assert counts(catalog) == (2, 42)
    shutil.rmtree(tree / "a" / "nested")
    assert counts(catalog) == (2, 42)
    shutil.rmtree(tree / "b")
    assert counts(catalog) == (1, 21)


def test_temporaries_are_never_read(hospital_runs, tmp_path):
    root, _ = hospital_runs
    run = tmp_path / "run"
    shutil.copytree(root / "run1", run)
    killed = run / "logs" / ".ingest-1234.tmp" / "abc"
    killed.mkdir(parents=True)
    for name in ("odometry.parquet", "logs.parquet", "reports.parquet"):
        (killed / name).write_bytes(b"PAR1 half a file")
    (run / ".corridors.parquet.x1y2.tmp").write_bytes(b"PAR1 half")
    (run / "logs" / ".logs.parquet.abcd.tmp").write_bytes(b"PAR1")
    r = cli("query", str(run), "select count(*) as n from corridors")
    assert r.exit_code == 0 and r.output.split() == ["n", "21"], r.output
    catalog = tmp_path / "cat.duckdb"
    register_runs(catalog, [run])
    r = cli("query", str(catalog), "select (select count(*) from corridors) as c, (select count(*) from logs) as l")
    assert r.exit_code == 0 and r.output.split() == ["c", "l", "21", "0"], r.output


def hold(catalog, seconds):
    """Another process holding the catalog read-write (a nightly, a duckdb shell)."""
    code = "import duckdb, sys, time; c = duckdb.connect(sys.argv[1]); print('held', flush=True); time.sleep(float(sys.argv[2]))"
    proc = subprocess.Popen([sys.executable, "-c", code, str(catalog), str(seconds)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


@pytest.fixture(scope="module")
def k96_run(k96_reports, tmp_path_factory):
    """A learned run; learning it again is up to date, so it only registers."""
    out = tmp_path_factory.mktemp("k96run") / "run"
    r = cli("learn", str(k96_reports), "--map", str(K96 / "map.yaml"), "--out", str(out), "--catalog", str(out.parent / "first.duckdb"))
    assert r.exit_code == 0, r.output
    return out


def relearn(k96_reports, out, catalog, wait_s):
    return cli("learn", str(k96_reports), "--map", str(K96 / "map.yaml"), "--out", str(out), "--catalog", str(catalog),
               env={"GROWBW_CATALOG_WAIT_S": str(wait_s)})


def test_a_busy_catalog_queues_the_run_and_loses_nothing(tmp_path, k96_reports, k96_run):
    catalog = tmp_path / "cat.duckdb"
    register_runs(catalog, [])
    holder = hold(catalog, 120)
    try:
        r = relearn(k96_reports, k96_run, catalog, 0.5)
    finally:
        holder.kill()
        holder.wait()
    assert r.exit_code == 0, r.output
    assert "the catalog is busy" in r.stderr and "queued" in r.stderr and f"queued for the catalog {catalog}" in r.stdout
    assert len(pending_runs(catalog)) == 1
    r = cli("query", str(catalog), "select count(*) as n from runs")  # the next command registers it
    assert r.exit_code == 0 and r.output.split() == ["n", "1"], r.output
    assert pending_runs(catalog) == {}


def test_registration_waits_for_a_brief_lock(tmp_path, k96_reports, k96_run):
    catalog = tmp_path / "cat.duckdb"
    register_runs(catalog, [])
    holder = hold(catalog, 1.5)
    try:
        r = relearn(k96_reports, k96_run, catalog, 60)
    finally:
        holder.wait()
    assert r.exit_code == 0, r.output
    assert "waiting up to 60 s for another process to release the catalog" in r.stderr
    assert f"registered in the catalog {catalog}" in r.stdout
    assert counts(catalog)[0] == 1


def test_a_brief_connection_holds_the_catalog_only_while_it_writes(tmp_path):
    catalog = tmp_path / "cat.duckdb"
    others = lambda: subprocess.run(  # noqa: E731
        [sys.executable, "-c", "import duckdb, sys; duckdb.connect(sys.argv[1], read_only=True).execute('select 1')", str(catalog)],
        capture_output=True, text=True, check=False).returncode
    with BriefConnection(catalog) as con:
        con.execute("CREATE TABLE t (x INTEGER)")
        con.execute("INSERT INTO t VALUES (?)", [1])
        assert others() == 0  # between statements, anyone may read
        con.execute("BEGIN TRANSACTION")
        con.executemany("INSERT INTO t VALUES (?)", [[2], [3]])
        assert others() != 0  # inside a transaction the file is held
        con.execute("COMMIT")
        assert others() == 0
        assert con.execute("SELECT count(*) FROM t").fetchone() == (3,)


def test_an_interactive_query_session(hospital_runs):
    _, catalog = hospital_runs
    r = cli("query", str(catalog), input="select count(*) as n\nfrom runs;\n.tables\nselect nonsense;\nselect 2 as m;\n.quit\nselect 3;\n")
    assert r.exit_code == 0, r.output
    out = r.stdout.split("\n")
    assert out[0:2] == ["n", "2"] and "corridors" in out[2].split() and out[3:5] == ["m", "2"]
    assert "error: " in r.stderr and "nonsense" in r.stderr and "3" not in r.stdout.split()
