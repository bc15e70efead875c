"""From messages to our records: a row of fields a message, then one record of it or many
records as Arrow columns.

`pipeline.logs.reader` turns each selected message into a row, the tuple of its fields that our
records keep: `row_of` makes it from a message the library decoded, `pipeline.logs.wire`
reads it straight from the bytes of the usual messages (same tuple, same values). Its
`messages()` makes one small record of each row (`record_of`); its `columns()` appends
each row to the pending rows of its type (`ColumnBuilder`) and takes them as Arrow arrays,
one per field, when enough are pending: no object a message, and a batch's ranges are one
float32 buffer.

A row's first field is the message's header stamp (int ns; a TFMessage's is its first
transform's, or 0); `pipeline.logs.reader` puts the log time in where the stamp is zero.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa

from pipeline.logs.types import (
    LASER_SCAN,
    ODOMETRY,
    RANGE,
    TF_MESSAGE,
    LaserScanRecord,
    OdometrySample,
    RangeRecord,
    Record,
    StaticTransforms,
    Transform,
)

__all__ = [
    "Row",
    "RecordColumns",
    "ColumnBuilder",
    "COLUMN_KINDS",
    "planar_yaw",
    "row_of",
    "record_of",
    "column_builder",
]

Row = tuple[Any, ...]
"""A message's fields, by type: (stamp_ns, x_m, y_m, yaw_rad, vx_mps, wz_radps, frame_id,
child_frame_id) for Odometry; (stamp_ns, frame_id, angle_min_rad, angle_increment_rad,
range_min_m, range_max_m, ranges_m) for LaserScan, `ranges_m` a sequence of floats;
(stamp_ns, frame_id, range_m, min_range_m, max_range_m, field_of_view_rad) for Range;
(stamp_ns, transforms: tuple of `Transform`) for TFMessage."""

COLUMN_KINDS = (ODOMETRY, LASER_SCAN, RANGE)
"""The message types `columns()` gives as columns; static transforms stay records."""


def planar_yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    """Heading of a quaternion, counter-clockwise about +z (ZYX Euler yaw); NaN if a
    component is not finite (atan2 would make a finite angle of some infinities)."""
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return yaw if math.isfinite(qx + qy + qz + qw) else math.nan


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _yaw(q: Any) -> float:
    return planar_yaw(q.x, q.y, q.z, q.w)


# --------------------------------------------------------------------------- rows and records


def _odometry_row(msg: Any) -> Row:
    pose, twist = msg.pose.pose, msg.twist.twist
    return (
        _stamp_ns(msg.header),
        float(pose.position.x),
        float(pose.position.y),
        _yaw(pose.orientation),
        float(twist.linear.x),
        float(twist.angular.z),
        str(msg.header.frame_id),
        str(msg.child_frame_id),
    )


def _laser_row(msg: Any) -> Row:
    return (
        _stamp_ns(msg.header),
        str(msg.header.frame_id),
        float(msg.angle_min),
        float(msg.angle_increment),
        float(msg.range_min),
        float(msg.range_max),
        msg.ranges,
    )


def _range_row(msg: Any) -> Row:
    return (  # Range.variance (Iron on) is not needed, so never read
        _stamp_ns(msg.header),
        str(msg.header.frame_id),
        float(msg.range),
        float(msg.min_range),
        float(msg.max_range),
        float(msg.field_of_view),
    )


def _static_transforms_row(msg: Any) -> Row:
    transforms = tuple(
        Transform(
            parent_frame=str(t.header.frame_id),
            child_frame=str(t.child_frame_id),
            x_m=float(t.transform.translation.x),
            y_m=float(t.transform.translation.y),
            yaw_rad=_yaw(t.transform.rotation),
        )
        for t in msg.transforms
    )
    return (_stamp_ns(msg.transforms[0].header) if msg.transforms else 0), transforms


_ROWS: dict[str, Callable[[Any], Row]] = {
    ODOMETRY: _odometry_row,
    LASER_SCAN: _laser_row,
    RANGE: _range_row,
    TF_MESSAGE: _static_transforms_row,
}


def row_of(msgtype: str, msg: Any) -> Row:
    """The row of a decoded message of type `msgtype` (one of the well-known four)."""
    return _ROWS[msgtype](msg)


def record_of(msgtype: str, row: Row) -> Record:
    """Our record of a message of type `msgtype`, from its row."""
    if msgtype == ODOMETRY:
        return OdometrySample(*row[1:])
    if msgtype == LASER_SCAN:
        frame_id, angle_min_rad, angle_increment_rad, range_min_m, range_max_m, ranges_m = row[1:]
        return LaserScanRecord(
            frame_id, angle_min_rad, angle_increment_rad, range_min_m, range_max_m, np.array(ranges_m, dtype=np.float32)
        )
    if msgtype == RANGE:
        return RangeRecord(*row[1:])
    return StaticTransforms(row[1])


# --------------------------------------------------------------------------- many messages as columns


class RecordColumns(NamedTuple):
    """Consecutive records of one message type as Arrow arrays, one per record field, plus
    `t_ns` (int64) and `topic` (string); each array has `rows` values, in stream order.

    The fields are named and typed as the ingest tables' columns: odometry float64 (and its
    two frame names), laser and sonar scalars float32, `ranges_m` list<float32>.
    """

    msgtype: str
    rows: int
    arrays: dict[str, pa.Array]


class ColumnBuilder:
    """The pending rows of one message type: `add` appends a message's fields, `take` makes
    them a `RecordColumns` and starts again.

    A subclass names its float fields (`FLOATS`, appended row by row by `add` into one list)
    and its string fields (`STRINGS`, one list each); `t_ns` and `topic` are always kept.
    """

    msgtype = ""
    FLOATS: tuple[str, ...] = ()
    FLOAT_TYPE: type = np.float32
    STRINGS: tuple[str, ...] = ("frame_id",)

    def __init__(self) -> None:
        self._t_ns: list[int] = []
        self._topics: list[str] = []
        self._floats: list[float] = []
        self._strings: tuple[list[str], ...] = tuple([] for _ in self.STRINGS)

    @property
    def rows(self) -> int:
        return len(self._t_ns)

    @property
    def values(self) -> int:
        """Values pending in list fields (a laser's beams), which a batch bounds too."""
        return 0

    def add(self, topic: str, t_ns: int, row: Row) -> int:
        """One message's row; returns how many rows are pending."""
        raise NotImplementedError

    def take(self) -> RecordColumns:
        """The pending rows as columns; none are pending after."""
        floats: np.ndarray = np.array(self._floats, dtype=self.FLOAT_TYPE).reshape(-1, len(self.FLOATS)).T.copy()
        arrays = {
            "t_ns": pa.array(np.array(self._t_ns, dtype=np.int64)),
            "topic": pa.array(self._topics, type=pa.string()),
        }
        arrays |= {name: pa.array(floats[k]) for k, name in enumerate(self.FLOATS)}
        named = zip(self.STRINGS, self._strings, strict=True)
        arrays |= {name: pa.array(values, type=pa.string()) for name, values in named}
        arrays |= self._take_more()
        columns = RecordColumns(self.msgtype, len(self._t_ns), arrays)
        self._t_ns.clear()
        self._topics.clear()
        self._floats.clear()
        for values in self._strings:
            values.clear()
        return columns

    def _take_more(self) -> dict[str, pa.Array]:
        """Fields that are neither floats nor strings, as arrays (none are pending after)."""
        return {}


class _OdometryColumns(ColumnBuilder):
    msgtype = ODOMETRY
    FLOATS = ("x_m", "y_m", "yaw_rad", "vx_mps", "wz_radps")
    FLOAT_TYPE = np.float64
    STRINGS = ("frame_id", "child_frame_id")

    def add(self, topic: str, t_ns: int, row: Row) -> int:
        self._floats.extend(row[1:6])
        frames, children = self._strings
        frames.append(row[6])
        children.append(row[7])
        self._topics.append(topic)
        self._t_ns.append(t_ns)
        return len(self._t_ns)


class _LaserColumns(ColumnBuilder):
    msgtype = LASER_SCAN
    FLOATS = ("angle_min_rad", "angle_increment_rad", "range_min_m", "range_max_m")

    def __init__(self) -> None:
        super().__init__()
        self._ranges: list[Any] = []
        self._beams = 0

    @property
    def values(self) -> int:
        return self._beams

    def add(self, topic: str, t_ns: int, row: Row) -> int:
        self._floats.extend(row[2:6])
        self._ranges.append(row[6])
        self._beams += len(row[6])
        self._strings[0].append(row[1])
        self._topics.append(topic)
        self._t_ns.append(t_ns)
        return len(self._t_ns)

    def _take_more(self) -> dict[str, pa.Array]:
        ranges = _float32_lists(self._ranges)
        self._ranges.clear()
        self._beams = 0
        return {"ranges_m": ranges}


def _float32_lists(rows: list[Any]) -> pa.ListArray:
    """Sequences of numbers (arrays of any float dtype or byte order, or lists) as one
    list<float32> array: their values copied once into one float32 buffer."""
    offsets = np.zeros(len(rows) + 1, dtype=np.int64)
    np.cumsum(list(map(len, rows)), out=offsets[1:])
    values = np.concatenate(rows, dtype=np.float32) if rows else np.zeros(0, dtype=np.float32)
    return pa.ListArray.from_arrays(pa.array(offsets).cast(pa.int32()), pa.array(values, type=pa.float32()))


class _RangeColumns(ColumnBuilder):
    msgtype = RANGE
    FLOATS = ("range_m", "min_range_m", "max_range_m", "field_of_view_rad")

    def add(self, topic: str, t_ns: int, row: Row) -> int:
        self._floats.extend(row[2:6])
        self._strings[0].append(row[1])
        self._topics.append(topic)
        self._t_ns.append(t_ns)
        return len(self._t_ns)


_BUILDERS: dict[str, type[ColumnBuilder]] = {
    ODOMETRY: _OdometryColumns,
    LASER_SCAN: _LaserColumns,
    RANGE: _RangeColumns,
}


def column_builder(msgtype: str) -> ColumnBuilder:
    """The builder of `msgtype`'s rows (one of `COLUMN_KINDS`)."""
    return _BUILDERS[msgtype]()
