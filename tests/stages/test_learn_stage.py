"""Stage `learn` on reports tables: stretches the map cannot explain are left out."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from pipeline.learn.grow_bw import LearnSettings
from pipeline.model.traces import Trace, traces_to_table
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
