"""The columns of a plain MCAP log read in bulk: `LogReader.columns` for the common case.

Each group of chunks (`pipeline.logs.mcap_bulk`) is read by kernels a message type at a
time (`pipeline.logs.bulk_kernels`): the fields of all its odometry, scans or echoes at
once, then the physics checks over them with each topic's state carried from group to
group in the same `Physics` the per-message path uses, then the kept rows as Arrow
arrays. A group where a kernel declines a message (a frame name that is not ASCII, bytes
the fast readers of `pipeline.logs.wire` would decline) goes through the per-message
loop (`pipeline.logs.rows.checked_rows`) instead, as do static transforms and whatever
`read_groups` hands over as a `Continuation`. The rows are then cut into batches exactly
where the per-message path's column builders cut them, so the tables come out the same,
row group for row group.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from pipeline.logs.bulk_kernels import (
    batch_cuts,
    gather_bytes,
    gather_ranges,
    laser_fields,
    laser_problems,
    odometry_checks,
    odometry_fields,
    range_fields,
    range_problems,
    stamp_checks,
)
from pipeline.logs.convert import COLUMN_KINDS, ColumnBuilder, RecordColumns, column_builder, record_of
from pipeline.logs.mcap_bulk import LAYOUTS, LIBRARY, BulkPlan, Continuation, Group, read_groups
from pipeline.logs.physics import (
    JUMP_SLACK_M,
    LASER_REASONS,
    MAX_SPEED_MPS,
    ODOMETRY_REASON,
    RANGE_REASONS,
    STAMP_REASON,
    Physics,
)
from pipeline.logs.rows import checked_rows
from pipeline.logs.source import Notes, RawMessage
from pipeline.logs.types import LASER_SCAN, ODOMETRY, RANGE, LogMessage

__all__ = ["bulk_columns"]

_ODOMETRY, _LASER, _RANGE, _RANGE_VARIANCE = (LAYOUTS.index(n) for n in ("odometry", "laser", "range", "range_variance"))
_PIECE_ROWS = 4096
_PIECE_VALUES = 1 << 20
"""Rows of a type (or beams) the per-message loop gathers before handing them on as one piece."""
_INT64_MAX = (1 << 63) - 1

Item = RecordColumns | LogMessage


def bulk_columns(
    plan: BulkPlan,
    physics: Physics,
    failed: Counter[str],
    notes: Notes,
    batch_rows: Mapping[str, int],
    batch_values: int,
    on_rows: Callable[[int], None],
) -> Iterator[Item]:
    """`LogReader.columns` of a file read in bulk: the same items, the same batches;
    `physics` and `failed` count what was dropped, `notes` gets the damaged chunks;
    `on_rows(n)` as rows are kept."""
    kinds = set(plan.kinds.values())
    batches = {t: _Batches(t, max(1, int(batch_rows[t])), batch_values) for t in COLUMN_KINDS if t in kinds}
    lost: list[str] = []
    for part in read_groups(plan, lost):
        if isinstance(part, Continuation):
            items: Iterable[Item] = _per_message(part.messages, plan.kinds, physics, failed)
        else:
            read = _in_bulk(plan, part, physics, failed)
            items = _per_message(part.raw(plan), plan.kinds, physics, failed) if read is None else read
        for item in items:
            if isinstance(item, LogMessage):
                on_rows(1)
                yield item
            else:
                on_rows(item.rows)
                yield from batches[item.msgtype].add(item)
    if lost:
        notes.warnings.append(plan.file.damaged_warning(lost))
    for batch in batches.values():
        yield from batch.flush()


def _per_message(raw: Iterable[RawMessage], kinds: Mapping[str, str], physics: Physics, failed: Counter[str]) -> Iterator[Item]:
    """The per-message loop over `raw`: rows as pieces of columns (static transforms as messages)."""
    builders: dict[str, ColumnBuilder] = {}
    for topic, msgtype, t_ns, row in checked_rows(raw, kinds, physics, failed):
        if msgtype not in COLUMN_KINDS:
            yield LogMessage(topic, t_ns, record_of(msgtype, row))
            continue
        builder = builders.get(msgtype)
        if builder is None:
            builder = builders[msgtype] = column_builder(msgtype)
        if builder.add(topic, t_ns, row) >= _PIECE_ROWS or builder.values >= _PIECE_VALUES:
            yield builder.take()
    for builder in builders.values():
        if builder.rows:
            yield builder.take()


def _in_bulk(plan: BulkPlan, group: Group, physics: Physics, failed: Counter[str]) -> list[Item] | None:
    """The group's items read by the kernels, or None (nothing counted) where one declines a message."""
    kind = plan.kind[group.channel]
    read: list[tuple[str, np.ndarray, tuple[Any, ...]]] = []
    for msgtype, which in ((ODOMETRY, kind == _ODOMETRY), (LASER_SCAN, kind == _LASER), (RANGE, (kind == _RANGE) | (kind == _RANGE_VARIANCE))):
        rows = np.flatnonzero(which)
        if not len(rows):
            continue
        start, length = group.start[rows], group.length[rows]
        if msgtype == ODOMETRY:
            fields = odometry_fields(group.buf, start, length)
        elif msgtype == LASER_SCAN:
            fields = laser_fields(group.buf, start, length)
        else:
            fields = range_fields(group.buf, start, length, kind[rows] == _RANGE_VARIANCE)
        ok, stamp = fields[0], fields[1]
        log_time = group.log_time[rows]
        if not ok.all() or np.any((stamp == 0) & (log_time > _INT64_MAX)):
            return None
        read.append((msgtype, rows, fields))
    items: list[Item] = []
    for msgtype, rows, (_, stamp, names, values, beams_at, beams) in read:
        t_ns = np.where(stamp == 0, group.log_time[rows].astype(np.int64), stamp)
        topic = plan.topic_index[group.channel[rows]]
        columns = _COLUMNS[msgtype](plan.topics, physics, group.buf, topic, t_ns, names, values, beams_at, beams)
        if columns.rows:
            items.append(columns)
    library = np.flatnonzero(kind == LIBRARY)
    if len(library):
        part = Group(group.buf, group.channel[library], group.log_time[library], group.start[library], group.length[library])
        items.extend(_per_message(part.raw(plan), plan.kinds, physics, failed))
    return items


def _stamps_checked(
    topics: tuple[str, ...], physics: Physics, codes: np.ndarray, topic: np.ndarray, t_ns: np.ndarray, reasons: tuple[str, ...]
) -> np.ndarray:
    """The stamp check after the others (`codes`), counted with them; the rows kept."""
    last_ns = physics.last_stamps(topics)
    stamp_checks(codes, topic, t_ns, last_ns, len(reasons) + 1)
    physics.keep_last_stamps(topics, last_ns)
    physics.counted(topics, topic, codes, (*reasons, STAMP_REASON))
    return codes == 0


def _strings(buf: np.ndarray, start: np.ndarray, length: np.ndarray) -> pa.Array:
    offsets, data = gather_bytes(buf, start, length)
    return pa.StringArray.from_buffers(len(start), pa.py_buffer(offsets), pa.py_buffer(data))


def _common(topics: tuple[str, ...], topic: np.ndarray, t_ns: np.ndarray, keep: np.ndarray) -> dict[str, pa.Array]:
    return {"t_ns": pa.array(t_ns[keep]), "topic": pa.array(topics, type=pa.string()).take(pa.array(topic[keep]))}


def _odometry(
    topics: tuple[str, ...], physics: Physics, buf: np.ndarray, topic: np.ndarray, t_ns: np.ndarray,
    names: np.ndarray, values: np.ndarray, _beams_at: np.ndarray, _beams: np.ndarray,
) -> RecordColumns:
    last_ns = physics.last_stamps(topics)
    pose, pose_t_ns = physics.odometry_state(topics)
    codes, jump_rows, jump_steps = odometry_checks(topic, t_ns, values, last_ns, pose, pose_t_ns, MAX_SPEED_MPS, JUMP_SLACK_M, 2)
    physics.counted(topics, topic, codes, (ODOMETRY_REASON, STAMP_REASON))
    keep = codes == 0
    physics.keep_last_stamps(topics, last_ns)
    kept_topics = np.bincount(topic[keep], minlength=len(topics)) > 0
    jumps = [(int(topic[r]), dx, dy) for r, (dx, dy) in zip(jump_rows.tolist(), jump_steps.tolist(), strict=True)]
    physics.keep_odometry_state(topics, pose, pose_t_ns, kept_topics, jumps)
    arrays = _common(topics, topic, t_ns, keep)
    for k, name in enumerate(("x_m", "y_m", "yaw_rad", "vx_mps", "wz_radps")):
        arrays[name] = pa.array(values[k][keep])
    kept = names[keep]
    arrays["frame_id"] = _strings(buf, kept[:, 0], kept[:, 1])
    arrays["child_frame_id"] = _strings(buf, kept[:, 2], kept[:, 3])
    return RecordColumns(ODOMETRY, int(keep.sum()), arrays)


def _laser(
    topics: tuple[str, ...], physics: Physics, buf: np.ndarray, topic: np.ndarray, t_ns: np.ndarray,
    names: np.ndarray, values: np.ndarray, beams_at: np.ndarray, beams: np.ndarray,
) -> RecordColumns:
    keep = _stamps_checked(topics, physics, laser_problems(values, buf, beams_at, beams), topic, t_ns, LASER_REASONS)
    arrays = _common(topics, topic, t_ns, keep)
    for k, name in enumerate(("angle_min_rad", "angle_increment_rad", "range_min_m", "range_max_m")):
        arrays[name] = pa.array(values[k][keep])
    kept = names[keep]
    arrays["frame_id"] = _strings(buf, kept[:, 0], kept[:, 1])
    offsets, ranges = gather_ranges(buf, beams_at[keep], beams[keep])
    arrays["ranges_m"] = pa.ListArray.from_arrays(pa.array(offsets), pa.array(ranges, type=pa.float32()))
    return RecordColumns(LASER_SCAN, int(keep.sum()), arrays)


def _range(
    topics: tuple[str, ...], physics: Physics, buf: np.ndarray, topic: np.ndarray, t_ns: np.ndarray,
    names: np.ndarray, values: np.ndarray, _beams_at: np.ndarray, _beams: np.ndarray,
) -> RecordColumns:
    keep = _stamps_checked(topics, physics, range_problems(values), topic, t_ns, RANGE_REASONS)
    arrays = _common(topics, topic, t_ns, keep)
    for k, name in enumerate(("range_m", "min_range_m", "max_range_m", "field_of_view_rad")):
        arrays[name] = pa.array(values[k][keep])
    kept = names[keep]
    arrays["frame_id"] = _strings(buf, kept[:, 0], kept[:, 1])
    return RecordColumns(RANGE, int(keep.sum()), arrays)


_COLUMNS = {ODOMETRY: _odometry, LASER_SCAN: _laser, RANGE: _range}


class _Batches:
    """The rows of one type cut into the batches the per-message path's builder makes:
    one as soon as `row_limit` rows or `value_limit` list values (beams) are pending."""

    def __init__(self, msgtype: str, row_limit: int, value_limit: int) -> None:
        self.msgtype = msgtype
        self._row_limit = row_limit
        self._value_limit = value_limit
        self._pending: list[RecordColumns] = []
        self._rows = 0
        self._values = 0

    def add(self, piece: RecordColumns) -> Iterator[RecordColumns]:
        """Take a piece of consecutive rows; the batches it completes."""
        ranges = piece.arrays.get("ranges_m")
        counts = np.diff(ranges.offsets.to_numpy()) if ranges is not None else np.zeros(piece.rows, np.int64)
        begin = 0
        for cut in batch_cuts(self._rows, self._values, counts.astype(np.int64), self._row_limit, self._value_limit).tolist():
            self._pending.append(_sliced(piece, begin, cut))
            yield self._take()
            begin = cut
        if begin < piece.rows:
            self._pending.append(_sliced(piece, begin, piece.rows))
            self._rows += piece.rows - begin
            self._values += int(counts[begin:].sum())

    def flush(self) -> Iterator[RecordColumns]:
        if self._rows:
            yield self._take()

    def _take(self) -> RecordColumns:
        names = self._pending[0].arrays
        arrays = {name: pa.concat_arrays([p.arrays[name] for p in self._pending]) for name in names}
        rows = sum(p.rows for p in self._pending)
        self._pending, self._rows, self._values = [], 0, 0
        return RecordColumns(self.msgtype, rows, arrays)


def _sliced(piece: RecordColumns, begin: int, end: int) -> RecordColumns:
    if begin == 0 and end == piece.rows:
        return piece
    return RecordColumns(piece.msgtype, end - begin, {n: a.slice(begin, end - begin) for n, a in piece.arrays.items()})
