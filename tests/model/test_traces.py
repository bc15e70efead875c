"""The reports table's optional columns of metres: kept through a round trip, NaN where
absent, and a column that is not numbers refused in one line."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.errors import ReportsError
from pipeline.model.traces import NO_READING, Trace, read_reports, traces_to_table


def _trace() -> Trace:
    return Trace("log", [0, 0, 1], np.full((3, 3), NO_READING), odometer_m=[0.0, 1.0, 1.2],
                 opening_m=[np.nan, 0.6, np.nan])


def test_odometer_and_openings_survive_a_round_trip_and_a_window(tmp_path):
    path = tmp_path / "reports.parquet"
    pq.write_table(traces_to_table([_trace()]), path)
    (back,) = read_reports(path)
    assert np.array_equal(back.odometer_m, [0.0, 1.0, 1.2])
    assert np.array_equal(back.opening_m, [np.nan, 0.6, np.nan], equal_nan=True)
    assert np.array_equal(back.window(1, 3).odometer_m, [1.0, 1.2])


def test_a_table_without_them_reads_as_unknown_and_one_with_text_there_is_refused(tmp_path):
    table = traces_to_table([_trace()])
    path = tmp_path / "old.parquet"
    pq.write_table(table.drop_columns(["odometer_m", "opening_m"]), path)
    (back,) = read_reports(path)
    assert np.isnan(back.odometer_m).all() and np.isnan(back.opening_m).all()
    bad = table.set_column(table.schema.get_field_index("odometer_m"), "odometer_m", pa.array(["a", "b", "c"]))
    pq.write_table(bad, tmp_path / "bad.parquet")
    with pytest.raises(ReportsError, match=r"bad\.parquet: column odometer_m: string is not metres"):
        read_reports(tmp_path / "bad.parquet")
