"""Execution traces: action and sensor reports in chronological order (paper section 4).

In memory a trace is two small integer arrays; on disk it is rows of the `reports` table,
one trace per `log_id`, with the names of `pipeline.model.params`'s enums as values.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.errors import ReportsError
from pipeline.model.params import N_ACTIONS, N_REPORTS, N_SENSORS, Action, Report, Sensor
from pipeline.tables import make_table, table_schema

__all__ = [
    "Trace",
    "NO_READING",
    "traces_to_table",
    "traces_from_table",
    "read_reports",
]

NO_READING = -1
"""Report code of a sensor that gave no reading at a step (it counts as no evidence)."""

OPTIONAL_COLUMNS = ("usable", "odometer_m", "opening_m")
"""Columns of the `reports` table that a table made elsewhere may lack."""

_ACTION_CODES = {a.label: a.value for a in Action}
_REPORT_CODES = {r.label: r.value for r in Report}


@dataclass(frozen=True)
class Trace:
    """One execution trace.

    actions: Action per step, shape (T,), int8.
    reports: Report per step and virtual sensor (front, left, right), shape (T, 3), int8;
        NO_READING where a sensor gave none.
    t_ns: time of each step, int nanoseconds, shape (T,).
    """

    name: str
    actions: np.ndarray
    reports: np.ndarray
    t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    usable: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """Per step, whether a corridor map can explain it, shape (T,); all True by default."""
    odometer_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Per step, calibrated metres driven along the axes since the log's start, shape (T,);
    NaN where unknown (the default: a trace without odometry)."""
    opening_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Per step, the odometer at the middle of the corridor-sized side opening attached to
    it, shape (T,); NaN where none."""

    def __post_init__(self) -> None:
        actions = np.asarray(self.actions, dtype=np.int8)
        reports = np.asarray(self.reports, dtype=np.int8).reshape(-1, N_SENSORS)
        if reports.shape[0] != actions.shape[0]:
            msg = f"trace {self.name}: {len(actions)} actions but {len(reports)} report rows"
            raise ValueError(msg)
        t_ns = np.asarray(self.t_ns, dtype=np.int64)
        if t_ns.size == 0:
            t_ns = np.arange(len(actions), dtype=np.int64)
        usable = np.asarray(self.usable, dtype=bool)
        if usable.size == 0:
            usable = np.ones(len(actions), dtype=bool)
        if t_ns.shape != actions.shape or usable.shape != actions.shape:
            msg = f"trace {self.name}: {len(actions)} actions but {len(t_ns)} times and {len(usable)} usable flags"
            raise ValueError(msg)
        for name in ("odometer_m", "opening_m"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.size == 0:
                values = np.full(len(actions), np.nan)
            if values.shape != actions.shape:
                msg = f"trace {self.name}: {len(actions)} actions but {len(values)} values of {name}"
                raise ValueError(msg)
            object.__setattr__(self, name, values)
        # the compiled kernels index by these codes unchecked: a bad one must not get there
        if actions.size and not (0 <= actions.min() and actions.max() < N_ACTIONS):
            msg = f"trace {self.name}: action codes must lie in [0, {N_ACTIONS})"
            raise ValueError(msg)
        if reports.size and not (NO_READING <= reports.min() and reports.max() < N_REPORTS):
            msg = f"trace {self.name}: report codes must lie in [{NO_READING}, {N_REPORTS})"
            raise ValueError(msg)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "reports", reports)
        object.__setattr__(self, "t_ns", t_ns)
        object.__setattr__(self, "usable", usable)

    def __len__(self) -> int:
        return len(self.actions)

    def window(self, start: int, stop: int, name: str | None = None) -> Trace:
        """Steps [start, stop) as a trace of their own."""
        return Trace(
            name or f"{self.name}[{start}:{stop}]",
            self.actions[start:stop],
            self.reports[start:stop],
            self.t_ns[start:stop],
            self.usable[start:stop],
            self.odometer_m[start:stop],
            self.opening_m[start:stop],
        )

    def usable_spans(self, min_steps: int = 2) -> list[tuple[int, int]]:
        """The runs [start, stop) of usable steps at least `min_steps` long."""
        edges = np.flatnonzero(np.diff(np.concatenate([[0], self.usable.astype(np.int8), [0]])))
        return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_steps]

    def usable_pieces(self, min_steps: int = 2) -> list[Trace]:
        """The runs of usable steps, each a trace of its own (the robot's place is unknown
        again after a stretch the map cannot explain); runs shorter than `min_steps` go."""
        spans = self.usable_spans(min_steps)
        if spans == [(0, len(self))]:
            return [self]
        return [self.window(a, b, f"{self.name}#{k + 1}") for k, (a, b) in enumerate(spans)]


def traces_to_table(traces: Sequence[Trace]) -> pa.Table:
    """The `reports` table of some traces."""
    labels = np.array([r.label for r in Report] + [None], dtype=object)
    action_labels = np.array([a.label for a in Action], dtype=object)
    cols: dict[str, list] = {n: [] for n in table_schema("reports").names}
    for tr in traces:
        n = len(tr)
        cols["log_id"].extend([tr.name] * n)
        cols["step"].extend(range(n))
        cols["t_ns"].extend(tr.t_ns.tolist())
        cols["action"].extend(action_labels[tr.actions].tolist())
        for k, sensor in enumerate(Sensor):
            cols[sensor.label].extend(labels[tr.reports[:, k]].tolist())
        cols["usable"].extend(tr.usable.tolist())
        for name in OPTIONAL_COLUMNS[1:]:
            values = getattr(tr, name)
            cols[name].extend(None if np.isnan(v) else v for v in values.tolist())
    return make_table("reports", cols)


def _codes(column: pa.ChunkedArray, codes: dict[str, int], source: str, what: str) -> np.ndarray:
    """A string column's codes, computed in Arrow (no Python string per row); nulls are
    NO_READING, except in the action column, which has none."""
    labels = list(codes)
    index = pc.index_in(column, value_set=pa.array(labels))
    missing = pc.and_(pc.is_null(index), pc.is_valid(column))
    if what == "action":
        missing = pc.or_(missing, pc.is_null(column))
    if pc.any(missing).as_py():
        first = pc.filter(column, missing)[0].as_py()
        msg = f"{source}: column {what}: {first!r} is not one of {', '.join(labels)}"
        raise ReportsError(msg)
    lookup = np.array([codes[label] for label in labels] + [NO_READING], dtype=np.int8)
    return lookup[pc.fill_null(index, len(labels)).to_numpy(zero_copy_only=False)]


class _Columns(NamedTuple):
    """One log's rows of a reports table, as codes."""

    step: np.ndarray
    actions: np.ndarray
    reports: np.ndarray
    t_ns: np.ndarray
    usable: np.ndarray
    odometer_m: np.ndarray
    opening_m: np.ndarray


def _metres(table: pa.Table, name: str, source: str) -> np.ndarray:
    """An optional column of metres as floats, NaN for nulls (all NaN where it is absent)."""
    if name not in table.column_names:
        return np.full(table.num_rows, np.nan)
    column = table[name]
    if not (pa.types.is_floating(column.type) or pa.types.is_integer(column.type) or pa.types.is_null(column.type)):
        raise ReportsError(f"{source}: column {name}: {column.type} is not metres (a number per step)")
    return pc.fill_null(pc.cast(column, pa.float64()), np.nan).to_numpy(zero_copy_only=False)


def _split_by_log(table: pa.Table, source: str) -> dict[str, _Columns]:
    """A reports table's rows as integer codes, per log_id (rows in table order)."""
    actions = _codes(table["action"], _ACTION_CODES, source, "action")
    reports = np.stack(
        [_codes(table[s.label], _REPORT_CODES, source, s.label) for s in Sensor], axis=1
    )
    step = table["step"].to_numpy()
    t_ns = table["t_ns"].to_numpy()
    usable = (
        table["usable"].to_numpy(zero_copy_only=False).astype(bool)
        if "usable" in table.column_names
        else np.ones(table.num_rows, dtype=bool)
    )
    distances = [_metres(table, name, source) for name in OPTIONAL_COLUMNS[1:]]
    names = pc.unique(table["log_id"])
    which = pc.index_in(table["log_id"], value_set=names).to_numpy(zero_copy_only=False)
    order = np.argsort(which, kind="stable")  # each log's rows together, in table order
    starts = np.searchsorted(which[order], np.arange(len(names) + 1))
    out = {}
    for k, log_id in enumerate(names.to_pylist()):
        rows = order[starts[k] : starts[k + 1]]
        out[str(log_id)] = _Columns(
            step[rows], actions[rows], reports[rows], t_ns[rows], usable[rows], *(d[rows] for d in distances)
        )
    return out


def _check_columns(names: Iterable[str], source: str) -> None:
    missing = [
        n for n in table_schema("reports").names if n not in set(names) and n not in OPTIONAL_COLUMNS
    ]
    if missing:
        msg = f"{source}: not a reports table: missing column(s) {', '.join(missing)}"
        raise ReportsError(msg)


def _trace(name: str, parts: Sequence[_Columns]) -> Trace:
    """A trace from some of its rows, in step order."""
    step = np.concatenate([p.step for p in parts])
    order = np.argsort(step, kind="stable")
    return Trace(
        name,
        np.concatenate([p.actions for p in parts])[order],
        np.concatenate([p.reports for p in parts])[order],
        np.concatenate([p.t_ns for p in parts])[order],
        np.concatenate([p.usable for p in parts])[order],
        np.concatenate([p.odometer_m for p in parts])[order],
        np.concatenate([p.opening_m for p in parts])[order],
    )


def traces_from_table(table: pa.Table, source: str = "<reports>") -> list[Trace]:
    """Split a `reports` table into traces, one per log_id (sorted), ordered by step."""
    _check_columns(table.column_names, source)
    if table.num_rows == 0:
        return []
    logs = _split_by_log(table, source)
    return [_trace(name, [logs[name]]) for name in sorted(logs)]


def read_reports(path: Path, batch_rows: int = 65_536) -> list[Trace]:
    """Read the traces of a `reports` Parquet file, a batch of rows at a time: the
    strings never all sit in memory, only the small integer codes of the traces."""
    try:
        parquet = pq.ParquetFile(path)
    except FileNotFoundError:
        raise ReportsError(f"{path}: no such file") from None
    except (pa.ArrowInvalid, OSError) as err:
        raise ReportsError(f"{path}: not a Parquet file ({err})") from err
    names = parquet.schema_arrow.names
    _check_columns(names, str(path))
    columns = [n for n in table_schema("reports").names if n in names]
    parts: dict[str, list[_Columns]] = {}
    for batch in parquet.iter_batches(batch_size=batch_rows, columns=columns):
        for name, rows in _split_by_log(pa.Table.from_batches([batch]), str(path)).items():
            parts.setdefault(name, []).append(rows)
    return [_trace(name, parts[name]) for name in sorted(parts)]
