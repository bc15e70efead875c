"""The DuckDB catalog: views over every registered run, for growbw query and plain duckdb."""

from __future__ import annotations

import duckdb
import numpy as np
import pytest
from typer.testing import CliRunner

from pipeline.errors import GrowbwError
from pipeline.model.traces import traces_to_table
from pipeline.results.catalog import register_runs
from pipeline.sim.sampling import sample_traces
from pipeline.tables import write_table
from stages.cli import app
from tests.helpers import EXAMPLES, readme_queries

MAP = EXAMPLES / "koenig96" / "map.yaml"


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory, koenig96, koenig96_truth):
    root = tmp_path_factory.mktemp("runs")
    catalog = root / "catalog.duckdb"
    for seed in (1, 2):
        traces = [s.trace for s in sample_traces(koenig96, koenig96_truth, np.random.default_rng(seed), name=f"night{seed}")]
        reports = write_table(traces_to_table(traces), root / f"r{seed}.parquet")
        r = CliRunner().invoke(app, ["learn", str(reports), "--map", str(MAP), "--out", str(root / f"run{seed}"), "--catalog", str(catalog)])
        assert r.exit_code == 0, r.output
        r = CliRunner().invoke(app, ["evaluate", str(root / f"run{seed}"), "--truth", str(EXAMPLES / "koenig96" / "truth.csv"), "--catalog", str(catalog)])
        assert r.exit_code == 0, r.output
    return root, catalog


def test_the_plain_duckdb_client_sees_every_run(two_runs):
    _, catalog = two_runs
    with duckdb.connect(str(catalog), read_only=True) as con:
        assert con.execute("select count(*) from runs").fetchone()[0] == 2
        assert con.execute("select count(distinct run_id) from corridors").fetchone()[0] == 2
        assert con.execute("select count(*) from metrics").fetchone()[0] == 2
        views = {r[0] for r in con.execute("select view_name from duckdb_views() where not internal").fetchall()}
        # one corridor's estimate across runs, in the order of their data
        rows = con.execute(
            "select r.run_id, c.learned_length_m from corridors c join runs r using (run_id) "
            "where c.corridor = 'c2' order by r.first_t_ns"
        ).fetchall()
    assert {"runs", "corridors", "corridor_lengths", "sensor_model", "actuator_model", "metrics", "posteriors", "usage", "rounds"} <= views
    assert len(rows) == 2 and all(length == 12 for _, length in rows)


def test_growbw_query_on_the_catalog_and_on_a_tree(two_runs):
    root, catalog = two_runs
    r = CliRunner().invoke(app, ["query", str(catalog), "select count(*) as n from posteriors"])
    assert r.exit_code == 0, r.output
    n = int(r.output.split()[1])
    assert n > 200
    r = CliRunner().invoke(app, ["query", str(root), "select count(distinct run_id) as runs from corridors"])
    assert r.output.split() == ["runs", "2"]


def test_a_new_run_shows_up_and_reregistering_is_harmless(two_runs, tmp_path):
    root, catalog = two_runs
    assert "runs" in register_runs(catalog, [root / "run1"])
    with duckdb.connect(str(catalog), read_only=True) as con:
        assert con.execute("select count(*) from growbw_runs").fetchone()[0] == 2


def test_a_file_that_is_not_a_catalog(tmp_path):
    bad = tmp_path / "x.duckdb"
    bad.write_text("not a database")
    with pytest.raises(GrowbwError, match="x.duckdb: cannot open the catalog"):
        register_runs(bad, [tmp_path])


def test_runs_inside_runs_count_once_and_a_vanished_run_breaks_nothing(two_runs, tmp_path):
    import shutil

    root, _ = two_runs
    tree = tmp_path / "tree"
    shutil.copytree(root / "run1", tree / "a")
    shutil.copytree(root / "run2", tree / "a" / "nested")
    shutil.copytree(root / "run2", tree / "b")
    catalog = tmp_path / "cat.duckdb"
    register_runs(catalog, [tree / "a", tree / "a" / "nested", tree / "b"])
    count = lambda: CliRunner().invoke(app, ["query", str(catalog), "select count(*) as n from runs"])  # noqa: E731
    assert count().output.split() == ["n", "3"]
    shutil.rmtree(tree / "b")
    after = count()
    assert after.exit_code == 0, after.output
    assert after.output.split() == ["n", "2"]
    with duckdb.connect(str(catalog), read_only=True) as con:  # and for the plain client too
        assert con.execute("select count(*) from runs").fetchone()[0] == 2


def test_a_table_is_not_a_catalog(two_runs):
    root, _ = two_runs
    r = CliRunner().invoke(app, ["query", str(root / "run1" / "corridors.parquet"), "select 1"])
    assert r.exit_code == 2 and "corridors.parquet: a table, not a run directory or a catalog" in r.output




def test_the_readme_s_queries_run_on_a_catalog(two_runs):
    _, catalog = two_runs
    queries = readme_queries("### Asking questions")
    assert len(queries) >= 6
    with duckdb.connect(str(catalog), read_only=True) as con:
        answered = [con.execute(q).fetchall() for q in queries]
    assert sum(bool(rows) for rows in answered) >= len(queries) - 2  # most say something
