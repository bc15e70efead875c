"""Stage `learn` on reports tables: stretches the map cannot explain are left out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.learn.grow_bw import LearnSettings
from pipeline.model.traces import Trace, traces_to_table
from pipeline.model.truth import load_truth
from pipeline.sim.sampling import sample_traces
from pipeline.tables import write_table
from stages.learn import learn_reports
from tests.helpers import EXAMPLES


def with_room_visit(trace: Trace, at: int, rng: np.random.Generator, steps: int = 25) -> Trace:
    """The robot leaves the map for a while: random actions, open space on every side."""
    actions = rng.integers(0, 3, steps)
    reports = np.tile([0, 4, 4], (steps, 1))
    usable = np.r_[np.ones(at, bool), np.zeros(steps, bool), np.ones(len(trace) - at, bool)]
    return Trace(
        trace.name,
        np.r_[trace.actions[:at], actions, trace.actions[at:]],
        np.r_[trace.reports[:at], reports, trace.reports[at:]],
        usable=usable,
    )


def learned_lengths(out):
    return {r["corridor"]: r["learned_length_m"] for r in pq.read_table(out / "corridors.parquet").to_pylist()}


def test_a_room_visit_is_left_out_and_reported(tmp_path, koenig96, koenig96_truth, rng):
    traces = [s.trace for s in sample_traces(koenig96, koenig96_truth, rng, coverage=2)]
    clean, visited = tmp_path / "clean.parquet", tmp_path / "visited.parquet"
    write_table(traces_to_table(traces), clean)
    write_table(traces_to_table([with_room_visit(traces[0], 40, rng), traces[1]]), visited)
    settings = LearnSettings()
    learn_reports([clean], EXAMPLES / "koenig96" / "map.yaml", tmp_path / "a", settings)
    b = learn_reports([visited], EXAMPLES / "koenig96" / "map.yaml", tmp_path / "b", settings)
    assert learned_lengths(tmp_path / "b") == learned_lengths(tmp_path / "a")
    usage = {u["log_id"]: u for u in b.usage.to_pylist()}
    first = usage[traces[0].name]
    assert first["steps"] == len(traces[0]) + 25 and first["usable_steps"] == len(traces[0])
    assert first["pieces"] == 2
    assert "in stretches the map cannot explain" in b.summary()


def test_a_relearn_that_dies_midway_is_not_taken_for_the_old_run(tmp_path, koenig96, koenig96_truth, rng, monkeypatch):
    import stages.learn as stage

    traces = [s.trace for s in sample_traces(koenig96, koenig96_truth, rng, coverage=1)]
    reports = write_table(traces_to_table(traces), tmp_path / "r.parquet")
    map_path, out = EXAMPLES / "koenig96" / "map.yaml", tmp_path / "run"
    first = learn_reports([reports], map_path, out, LearnSettings())
    assert learn_reports([reports], map_path, out, LearnSettings()).result is None  # up to date

    def dies(table, path, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(stage, "write_table", dies)
    try:
        learn_reports([reports], map_path, out, LearnSettings(algorithm="bw"))
    except KeyboardInterrupt:
        pass
    monkeypatch.undo()
    again = learn_reports([reports], map_path, out, LearnSettings())
    assert again.result is not None and again.run_id == first.run_id


def test_learn_as_make_learn_does_finds_the_map_and_ends_with_its_outputs(tmp_path, monkeypatch):
    """`make learn LOG=run.mcap`: the map beside the log, then `evaluate`; the last lines say
    where everything is, and the report has the score and the log's file name."""
    import shutil

    from typer.testing import CliRunner

    from stages.cli import app
    from stages.simulate import simulate_log

    hallway = EXAMPLES / "hallway"
    log = tmp_path / "robot" / "run.mcap"
    simulate_log(hallway / "map.yaml", hallway / "truth.csv", log, 1, 2, "laser", "mcap")
    shutil.copy(hallway / "map.yaml", log.parent / "map.yaml")
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["learn", str(log), "--out", "out", "--catalog", "cat.duckdb"])
    assert r.exit_code == 0, r.output
    assert f"map: {log.parent / 'map.yaml'} (found beside {log})" in r.stderr
    last = r.stdout.strip().splitlines()[-2:]
    assert last[0] == "outputs in out/: report.html, map.mcap, model.json, plots/ and the tables (*.parquet)"
    assert last[1].endswith(f"registered in the catalog {tmp_path / 'cat.duckdb'}")
    r = CliRunner().invoke(app, ["evaluate", "out", "--truth", str(hallway / "truth.csv"), "--catalog", "cat.duckdb"])
    assert r.exit_code == 0, r.output
    assert r.stdout.strip().splitlines()[-1].startswith("report with the score: out/report.html")
    html = (tmp_path / "out" / "report.html").read_text()
    assert "Score:" in html and "at a tolerance of 0 m" in html
    assert "<td>run.mcap</td>" in html and " UTC</td>" in html
    # lengths finer than a metre, measured over the traversals: near the truth, inside their interval
    truth = load_truth(hallway / "truth.csv")
    rows = pq.read_table(tmp_path / "out" / "corridors.parquet").to_pylist()
    errors = sorted(abs(r["length_m"] - truth[r["corridor"]]) for r in rows)
    assert errors[len(errors) // 2] <= 0.25, errors
    assert all(r["length_lo_m"] <= r["length_m"] <= r["length_hi_m"] for r in rows)
    assert sum(r["traversals"] > 0 for r in rows) >= 0.8 * len(rows)


def test_a_map_is_found_beside_a_bag_else_in_data_raw_else_one_line(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from pipeline.errors import MapError
    from stages.cli import app
    from stages.learn import find_map

    bag = tmp_path / "site" / "run_bag"
    bag.mkdir(parents=True)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag / "run_bag_0.mcap").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MapError, match=r"run_bag: no map given \(--map, or MAP= for make learn\) and no map.yaml beside it nor data/raw/map.yaml"):
        find_map([bag])
    (tmp_path / "data" / "raw").mkdir(parents=True)
    (tmp_path / "data" / "raw" / "map.yaml").write_text("x")
    assert find_map([bag]) == (Path("data/raw/map.yaml"), f"none beside {bag}: the default data/raw/map.yaml")
    (tmp_path / "site" / "map.yaml").write_text("x")
    assert find_map([bag])[0] == tmp_path / "site" / "map.yaml"
    assert find_map([bag / "run_bag_0.mcap"])[0] == tmp_path / "site" / "map.yaml"
    (tmp_path / "data" / "raw" / "map.yaml").unlink()
    (tmp_path / "site" / "map.yaml").unlink()
    r = CliRunner().invoke(app, ["learn", str(bag), "--out", "o"])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "no map given" in r.output
