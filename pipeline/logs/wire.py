"""Reading a message's fields straight from its bytes, for the three message types of the
hot path in their standard definitions.

Decoding with rosbags or mcap_ros2 builds a tree of objects per message (an Odometry is
thirteen of them and two covariance arrays); that costs more than everything else ingest
does. Odometry, LaserScan and Range make up nearly every message of a log, and in ROS 2
CDR (little-endian) or ROS 1 serialisation their layout is fixed but for a few strings
and the laser's two float32 sequences. `fast_reader(msgtype, encoding, definitions)`
gives the reader of such messages, or None unless `definitions` (rosbags' `fielddefs`,
by type name) define `msgtype` exactly as the standard ones do (ROS 2 Humble or Jazzy,
ROS 1 Noetic). A reader returns the message's row, the tuple `logconvert.row_of` makes
of the decoded message:

| type        | row                                                                        |
|-------------|----------------------------------------------------------------------------|
| `Odometry`  | (stamp_ns, x_m, y_m, yaw_rad, vx_mps, wz_radps, frame_id, child_frame_id)  |
| `LaserScan` | (stamp_ns, frame_id, angle_min_rad, angle_increment_rad, range_min_m,      |
|             | range_max_m, ranges_m: shape (beams,) float32, a view of the bytes)        |
| `Range`     | (stamp_ns, frame_id, range_m, min_range_m, max_range_m, field_of_view_rad) |

A reader is strict, never lenient: a message it does not recognise to the byte (big-endian
or with CDR options, shorter or longer than its fields, a string without its terminator,
with a NUL inside or not UTF-8, a sequence past the end) it declines with None, and the
library decodes it, or fails and the message is counted undecodable, as without readers.
Whatever a reader accepts, both libraries decode to the same values, so readers change
the speed of reading and nothing else.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore

from pipeline.logs.convert import planar_yaw
from pipeline.logs.types import LASER_SCAN, ODOMETRY, RANGE

__all__ = ["FastReader", "fast_reader", "cdr_layout"]

FastReader = Callable[[bytes], tuple[Any, ...] | None]
"""A message's bytes -> its row, or None where the bytes are not plainly a standard message."""

_CDR_LE = b"\x00\x01\x00\x00"  # CDR little-endian encapsulation, no options
_STAMP = struct.Struct("<iI").unpack_from  # builtin_interfaces/Time: sec, nanosec
_U32 = struct.Struct("<I").unpack_from
_F64 = struct.Struct("<d").unpack_from
_POSE = struct.Struct("<7d").unpack_from  # position x, y, z, orientation x, y, z, w
_LASER = struct.Struct("<7fI").unpack_from  # angle min, max, increment, time increment, scan time,
# range min, max (float32); then the number of beams
_RANGE = struct.Struct("<4f").unpack_from  # field of view, min range, max range, range
_NS = 1_000_000_000
_POSES_BYTES = 85 * 8  # pose (7), its covariance (36), twist (6), its covariance (36): float64
_TWIST_LINEAR_X = (7 + 36) * 8
_TWIST_ANGULAR_Z = _TWIST_LINEAR_X + 5 * 8


class _Declined(Exception):
    """The bytes are not plainly a standard message: the library decides."""


def _text(data: bytes, start: int, end: int) -> str:
    if end > len(data):
        raise _Declined
    raw = bytes(data[start:end])
    if b"\x00" in raw:
        raise _Declined
    return raw.decode()


def _cdr_string(data: bytes, pos: int) -> tuple[str, int]:
    """A CDR string at `pos` (4-aligned): length with its terminating NUL, then the bytes."""
    (length,) = _U32(data, pos)
    end = pos + 4 + length
    if length < 1 or end > len(data) or data[end - 1] != 0:
        raise _Declined
    return _text(data, pos + 4, end - 1), end


def _ros1_string(data: bytes, pos: int) -> tuple[str, int]:
    (length,) = _U32(data, pos)
    end = pos + 4 + length
    return _text(data, pos + 4, end), end


def _cdr_align(pos: int, size: int) -> int:
    """CDR aligns to the field's size from the end of the 4-byte encapsulation."""
    return 4 + ((pos - 4 + size - 1) & -size)


def _cdr_header(data: bytes) -> tuple[int, str, int]:
    """stamp_ns, frame_id and the position after the std_msgs/Header a CDR message starts with."""
    if data[:4] != _CDR_LE:
        raise _Declined
    sec, nanosec = _STAMP(data, 4)
    frame_id, end = _cdr_string(data, 12)
    return sec * _NS + nanosec, frame_id, end


def _ros1_header(data: bytes) -> tuple[int, str, int]:
    """The same for ROS 1, whose header starts with a uint32 seq."""
    sec, nanosec = _STAMP(data, 4)
    frame_id, end = _ros1_string(data, 12)
    return sec * _NS + nanosec, frame_id, end


def _cdr_end(data: bytes, end: int) -> None:
    """A CDR message may end in up to 3 bytes of padding (as rosbags allows), no more."""
    if not end <= len(data) <= end + 3:
        raise _Declined


def _ros1_end(data: bytes, end: int) -> None:
    if len(data) != end:
        raise _Declined


def _odometry_at(data: bytes, stamp_ns: int, frame_id: str, child_frame_id: str, pos: int) -> tuple[Any, ...]:
    x, y, _z, qx, qy, qz, qw = _POSE(data, pos)
    (vx,) = _F64(data, pos + _TWIST_LINEAR_X)
    (wz,) = _F64(data, pos + _TWIST_ANGULAR_Z)
    return stamp_ns, x, y, planar_yaw(qx, qy, qz, qw), vx, wz, frame_id, child_frame_id


def _odometry_cdr(data: bytes) -> tuple[Any, ...]:
    stamp_ns, frame_id, pos = _cdr_header(data)
    child_frame_id, pos = _cdr_string(data, _cdr_align(pos, 4))
    pos = _cdr_align(pos, 8)
    _cdr_end(data, pos + _POSES_BYTES)
    return _odometry_at(data, stamp_ns, frame_id, child_frame_id, pos)


def _odometry_ros1(data: bytes) -> tuple[Any, ...]:
    stamp_ns, frame_id, pos = _ros1_header(data)
    child_frame_id, pos = _ros1_string(data, pos)
    _ros1_end(data, pos + _POSES_BYTES)
    return _odometry_at(data, stamp_ns, frame_id, child_frame_id, pos)


def _laser_at(data: bytes, stamp_ns: int, frame_id: str, pos: int) -> tuple[tuple[Any, ...], int]:
    """The row of a LaserScan whose fields after the header start at `pos` (4-aligned in
    both serialisations), and where it ends."""
    angle_min, _, angle_increment, _, _, range_min, range_max, beams = _LASER(data, pos)
    pos += 32
    if pos + 4 * beams + 4 > len(data):
        raise _Declined
    ranges = np.frombuffer(data, dtype="<f4", count=beams, offset=pos)
    pos += 4 * beams
    (intensities,) = _U32(data, pos)
    row = (stamp_ns, frame_id, angle_min, angle_increment, range_min, range_max, ranges)
    return row, pos + 4 + 4 * intensities


def _laser_cdr(data: bytes) -> tuple[Any, ...]:
    stamp_ns, frame_id, pos = _cdr_header(data)
    row, end = _laser_at(data, stamp_ns, frame_id, _cdr_align(pos, 4))
    _cdr_end(data, end)
    return row


def _laser_ros1(data: bytes) -> tuple[Any, ...]:
    stamp_ns, frame_id, pos = _ros1_header(data)
    row, end = _laser_at(data, stamp_ns, frame_id, pos)
    _ros1_end(data, end)
    return row


def _range_cdr(data: bytes, variance: bool) -> tuple[Any, ...]:
    stamp_ns, frame_id, pos = _cdr_header(data)
    pos = _cdr_align(pos + 1, 4)  # radiation_type (uint8), then float32s
    field_of_view, min_range, max_range, range_m = _RANGE(data, pos)
    _cdr_end(data, pos + (20 if variance else 16))
    return stamp_ns, frame_id, range_m, min_range, max_range, field_of_view


def _range_ros1(data: bytes) -> tuple[Any, ...]:
    stamp_ns, frame_id, pos = _ros1_header(data)
    field_of_view, min_range, max_range, range_m = _RANGE(data, pos + 1)
    _ros1_end(data, pos + 17)
    return stamp_ns, frame_id, range_m, min_range, max_range, field_of_view


def _strict(read: Callable[[bytes], tuple[Any, ...]]) -> FastReader:
    """`read`, with None wherever it declines or runs off the end of the bytes."""

    def reader(data: bytes) -> tuple[Any, ...] | None:
        try:
            return read(data)
        except (_Declined, struct.error, UnicodeDecodeError):
            return None

    return reader


_READERS: dict[tuple[str, str, str], FastReader] = {
    (ODOMETRY, "cdr", "humble"): _strict(_odometry_cdr),
    (LASER_SCAN, "cdr", "humble"): _strict(_laser_cdr),
    (RANGE, "cdr", "humble"): _strict(lambda data: _range_cdr(data, variance=False)),
    (RANGE, "cdr", "jazzy"): _strict(lambda data: _range_cdr(data, variance=True)),  # Range.variance, Iron on
    (ODOMETRY, "ros1", "noetic"): _strict(_odometry_ros1),
    (LASER_SCAN, "ros1", "noetic"): _strict(_laser_ros1),
    (RANGE, "ros1", "noetic"): _strict(_range_ros1),
}
_STORES = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY, "noetic": Stores.ROS1_NOETIC}


def fast_reader(msgtype: str, encoding: str, definitions: Mapping[str, Any]) -> FastReader | None:
    """The fast reader of `msgtype` messages serialised as `encoding` ("cdr" or "ros1"),
    if `definitions` (type name -> rosbags field definitions) define it as a standard
    distribution does; else None (the library decodes every message)."""
    try:
        tree = _tree(definitions, msgtype)
    except (KeyError, TypeError, ValueError):
        return None
    for (name, coding, distro), reader in _READERS.items():
        if name == msgtype and coding == encoding and tree == _standard_tree(msgtype, distro):
            return reader
    return None


@cache
def _standard_tree(msgtype: str, distro: str) -> tuple[Any, ...]:
    return _tree(get_typestore(_STORES[distro]).fielddefs, msgtype)


def _tree(definitions: Mapping[str, Any], msgtype: str) -> tuple[Any, ...]:
    """A type's fields, nested types expanded: what fixes its layout (constants do not)."""
    _, fields = definitions[msgtype]
    return tuple((name, _node(definitions, desc)) for name, desc in fields)


def _node(definitions: Mapping[str, Any], desc: Any) -> Any:
    kind, detail = desc
    if kind == Nodetype.NAME:  # a nested message
        return (int(kind), _tree(definitions, detail))
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):  # (element, length or bound)
        element, size = detail
        return (int(kind), _node(definitions, element), size)
    return (int(kind), tuple(detail))  # BASE: (type name, string bound)


_CDR_LAYOUTS = {
    _READERS[(ODOMETRY, "cdr", "humble")]: "odometry",
    _READERS[(LASER_SCAN, "cdr", "humble")]: "laser",
    _READERS[(RANGE, "cdr", "humble")]: "range",
    _READERS[(RANGE, "cdr", "jazzy")]: "range_variance",
}


def cdr_layout(reader: FastReader | None) -> str | None:
    """Which standard CDR layout a reader of `fast_reader` reads ("odometry", "laser",
    "range", "range_variance"), for the bulk path's kernels (`pipeline.logs.bulk_kernels`);
    None for no reader or a ROS 1 one."""
    return _CDR_LAYOUTS.get(reader) if reader is not None else None
