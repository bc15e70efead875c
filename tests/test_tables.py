"""Schemas and atomic Parquet writes; the reports table round trip."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.errors import ReportsError, TableError
from pipeline.model.traces import NO_READING, Trace, traces_from_table, traces_to_table
from pipeline.tables import make_table, read_table, table_names, table_schema, write_table


def test_every_table_has_a_documented_schema():
    names = table_names()
    for name in ("corridors", "corridor_lengths", "sensor_model", "actuator_model", "runs", "metrics", "reports"):
        assert name in names
    for name in names:
        schema = table_schema(name)
        assert all(f.metadata and f.metadata[b"description"] for f in schema), name


def test_make_table_rejects_unknown_and_missing_columns():
    with pytest.raises(KeyError, match="no such column"):
        make_table("actuator_model", {"action": [], "outcome": [], "probability": [], "extra": []})
    with pytest.raises(KeyError, match="missing column"):
        make_table("actuator_model", {"action": []})


def test_a_failed_write_leaves_the_old_file_whole(tmp_path, monkeypatch):
    path = tmp_path / "t.parquet"
    write_table(pa.table({"x": [1, 2, 3]}), path)

    def broken(table, where, **kwargs):
        with open(where, "wb") as f:
            f.write(b"PAR1 half a file")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    with pytest.raises(OSError, match="disk full"):
        write_table(pa.table({"x": [9]}), path)
    monkeypatch.undo()
    assert pq.read_table(path)["x"].to_pylist() == [1, 2, 3]
    assert [p.name for p in tmp_path.iterdir()] == ["t.parquet"]  # no temporary left


def test_reports_round_trip(rng):
    traces = [
        Trace(f"log{i}", rng.integers(0, 3, n), rng.integers(-1, 5, (n, 3)), np.arange(n) * 7)
        for i, n in enumerate((5, 11))
    ]
    back = traces_from_table(traces_to_table(traces))
    assert [t.name for t in back] == ["log0", "log1"]
    for a, b in zip(traces, back):
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.reports, b.reports)
        np.testing.assert_array_equal(a.t_ns, b.t_ns)
    table = traces_to_table(traces)
    assert table["front"].null_count == int((np.concatenate([t.reports[:, 0] for t in traces]) == NO_READING).sum())


@pytest.mark.parametrize(
    ("actions", "reports", "problem"),
    [([3], [[0, 0, 0]], "action codes"), ([-1], [[0, 0, 0]], "action codes"), ([0], [[0, 5, 0]], "report codes"), ([0], [[-2, 0, 0]], "report codes")],
)
def test_a_trace_with_codes_the_kernels_cannot_index_is_refused(actions, reports, problem):
    with pytest.raises(ValueError, match=problem):
        Trace("bad", actions, reports)
    with pytest.raises(ValueError, match="times"):
        Trace("short", [0, 1], [[0, 0, 0]] * 2, t_ns=[5])


def test_a_table_written_before_a_nullable_column_was_added_reads_it_as_nulls(tmp_path):
    schema = table_schema("runs")
    full = make_table("runs", {f.name: [None if f.nullable else "x" if pa.types.is_string(f.type) else 0] for f in schema})
    old = full.drop_columns(["min_m", "max_m"])
    back = read_table("runs", write_table(old, tmp_path / "runs.parquet"))
    assert back.column("max_m").to_pylist() == [None] and back.schema.field("max_m").type == pa.int64()
    with pytest.raises(TableError, match=r"runs\.parquet: not a runs table: missing column\(s\) seed"):
        read_table("runs", write_table(full.drop_columns(["seed"]), tmp_path / "runs.parquet"))


def test_reports_with_unknown_values_are_rejected():
    table = traces_to_table([Trace("a", [0, 1], [[0, 0, 0], [1, 1, 1]])])
    bad = table.set_column(table.schema.get_field_index("action"), "action", pa.array(["forward", "jump"]))
    with pytest.raises(ReportsError, match=r"r\.parquet: column action: 'jump' is not one of forward, turn_left, turn_right"):
        traces_from_table(bad, "r.parquet")
    with pytest.raises(ReportsError, match="missing column"):
        traces_from_table(pa.table({"step": [0]}), "r.parquet")


def test_reports_are_read_in_batches_into_the_same_traces(tmp_path, rng):
    traces = [Trace(f"log{i}", rng.integers(0, 3, n), rng.integers(-1, 5, (n, 3))) for i, n in enumerate((700, 333))]
    table = traces_to_table(traces)
    shuffled = table.take(rng.permutation(table.num_rows))  # rows in any order
    path = write_table(shuffled, tmp_path / "r.parquet", row_group_size=100)
    from pipeline.model.traces import read_reports

    back = read_reports(path, batch_rows=64)
    for a, b in zip(traces, back):
        assert a.name == b.name
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.reports, b.reports)
