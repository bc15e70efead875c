"""Reading robot logs (CONTRACT section 3) as a stream of small typed records, in time order.

One entry point, `open_log(path)`, recognises the container by its bytes, not its name:

| container   | what                                               | read with                      |
|-------------|----------------------------------------------------|--------------------------------|
| `mcap`      | a plain MCAP file (ROS 2: `ros2msg` schemas, CDR)  | mcap + mcap_ros2 DecoderFactory |
| `ros2-mcap` | a ROS 2 bag directory with MCAP storage            | rosbags AnyReader              |
| `ros2-db3`  | a ROS 2 bag directory with sqlite3 storage         | rosbags AnyReader              |
| `ros1`      | a ROS 1 bag (format 2.0)                           | rosbags AnyReader              |

Topics are found by message type (`nav_msgs/msg/Odometry`, `sensor_msgs/msg/LaserScan`,
`sensor_msgs/msg/Range`, `/tf_static` as `tf2_msgs/msg/TFMessage`) and checked before the
main loop. A log cut by a power cut yields the messages before the cut and a warning: when
rosbags cannot open a damaged bag, its storage is read directly (MCAP record by record, a
sqlite3 file page by page, a ROS 1 bag record by record), never all at once.

Every time is an int of nanoseconds (`t_ns`): the header stamp, or the log time where the
stamp is zero. Every user error is a `LogError` whose message is one line naming the file.

This module is the public API: opening, choosing the topics, streaming the records (one by
one, or as Arrow columns for ingest), and the sensor mounts. The rest is one module per
concept, none importing this one:

| module                   | what                                                          |
|--------------------------|---------------------------------------------------------------|
| `pipeline.logs.types`      | well-known names and the record types (re-exported here)      |
| `pipeline.logs.convert`    | messages to rows, then to records or to columns in batches    |
| `pipeline.logs.wire`       | the rows of the usual messages read straight from their bytes |
| `pipeline.logs.source`     | the backend contract: raw messages, damage notes              |
| `pipeline.logs.containers` | detecting the container, choosing the backend and fallbacks   |
| `pipeline.logs.rosbags_reader`  | rosbags' AnyReader, the first choice for bags                 |
| `pipeline.logs.mcap_reader`    | MCAP by its index, or record by record when cut               |
| `pipeline.logs.ros1_recovery`       | ROS 1 bags record by record, for cut or unindexed ones        |
| `pipeline.logs.db3_recovery`   | sqlite3 storage by query, or page by page when cut            |
| `pipeline.logs.rows`           | raw messages to checked rows, the order ties take             |
| `pipeline.logs.mcap_bulk`      | a plain MCAP's chunks whole, in groups, in that order         |
| `pipeline.logs.bulk_columns`   | `columns()` of such a file: kernels, physics, the same batches |
| `pipeline.logs.bulk_kernels`   | the compiled loops of the bulk path (numba)                   |
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from pipeline.errors import LogError
from pipeline.logs.containers import detect_container, open_source
from pipeline.logs.mcap_reader import McapSource
from pipeline.logs.physics import Physics
from pipeline.logs.convert import COLUMN_KINDS, RecordColumns, Row, column_builder, record_of
from pipeline.logs.rows import checked_rows, tie_sorted, undecoded_warnings
from pipeline.logs.source import Notes, Source, one_line
from pipeline.logs.types import (
    BASE_FRAME,
    CONTAINERS,
    LASER_SCAN,
    ODOMETRY,
    RANGE,
    ROS2_STORES,
    TF_MESSAGE,
    TF_STATIC,
    LaserScanRecord,
    LogMessage,
    OdometrySample,
    RangeRecord,
    Record,
    StaticTransforms,
    TopicInfo,
    Transform,
)

if TYPE_CHECKING:
    from pipeline.logs.mcap_bulk import BulkPlan

__all__ = [
    "ODOMETRY",
    "LASER_SCAN",
    "RANGE",
    "TF_MESSAGE",
    "TF_STATIC",
    "BASE_FRAME",
    "CONTAINERS",
    "ROS2_STORES",
    "OdometrySample",
    "LaserScanRecord",
    "RangeRecord",
    "Transform",
    "StaticTransforms",
    "Record",
    "LogMessage",
    "RecordColumns",
    "TopicInfo",
    "TopicOverride",
    "Selection",
    "Mount",
    "LogReader",
    "open_log",
    "detect_container",
    "resolve_mounts",
]


TopicOverride = Mapping[str, str | Sequence[str]]
"""Explicit topics: `{"odometry": "/wheel_odom", "range": ["/scan"], "tf_static": "/tf_static"}`."""


@dataclass(frozen=True)
class Selection:
    """The topics a reader streams: one odometry, the range topics (all laser or all sonar)."""

    odometry: str
    range_topics: tuple[str, ...]
    sensor: str  # "laser" | "sonar"
    tf_static: str | None = None

    def kinds(self) -> dict[str, str]:
        """Topic -> message type, for every selected topic."""
        kinds = {self.odometry: ODOMETRY}
        kinds |= dict.fromkeys(self.range_topics, LASER_SCAN if self.sensor == "laser" else RANGE)
        if self.tf_static:
            kinds[self.tf_static] = TF_MESSAGE
        return kinds


@dataclass(frozen=True, slots=True)
class Mount:
    """Where a range sensor sits on the robot: `base_link` -> its frame, planar."""

    frame_id: str
    x_m: float
    y_m: float
    yaw_rad: float
    source: str  # "tf_static" | "assumed"


# --------------------------------------------------------------------------- topic selection


def _describe(topics: Mapping[str, TopicInfo]) -> str:
    listed = ", ".join(f"{name} [{info.msgtype}]" for name, info in sorted(topics.items()))
    return f"topics: {listed or 'none'}"


def _of_type(topics: Mapping[str, TopicInfo], msgtype: str) -> list[str]:
    """Topics of a type that have messages, most messages first, then by name."""
    found = [(name, info.count) for name, info in topics.items() if info.msgtype == msgtype and info.count]
    return [name for name, _ in sorted(found, key=lambda nc: (-nc[1], nc[0]))]


def _select(path: Path, topics: Mapping[str, TopicInfo], override: TopicOverride | None) -> tuple[Selection, list[str]]:
    """Choose the topics to stream (by type, or as overridden); LogError if something is missing."""
    override = dict(override or {})
    unknown = set(override) - {"odometry", "range", "tf_static"}
    if unknown:
        msg = f"{path}: topic override: unknown key(s) {', '.join(sorted(unknown))} (odometry, range, tf_static)"
        raise LogError(msg)
    notes: list[str] = []
    odometry = _pick_odometry(path, topics, override.get("odometry"), notes)
    ranges, sensor = _pick_ranges(path, topics, override.get("range"), notes)
    tf_static = _pick_tf_static(path, topics, override.get("tf_static"))
    return Selection(odometry, ranges, sensor, tf_static), notes


def _check_override(path: Path, topics: Mapping[str, TopicInfo], name: str, allowed: Collection[str]) -> str:
    if name not in topics:
        msg = f"{path}: topic override: no topic {name} in the log ({_describe(topics)})"
        raise LogError(msg)
    if topics[name].msgtype not in allowed:
        msg = f"{path}: topic override: {name} is {topics[name].msgtype}, not {' or '.join(allowed)}"
        raise LogError(msg)
    return name


def _pick_odometry(path: Path, topics: Mapping[str, TopicInfo], wanted: Any, notes: list[str]) -> str:
    if wanted is not None:
        return _check_override(path, topics, str(wanted), (ODOMETRY,))
    found = _of_type(topics, ODOMETRY)
    if not found:
        declared = [n for n, i in topics.items() if i.msgtype == ODOMETRY]
        reason = f"{', '.join(declared)} has no messages" if declared else f"no {ODOMETRY} topic"
        msg = f"{path}: no odometry: {reason} ({_describe(topics)})"
        raise LogError(msg)
    if len(found) > 1:
        notes.append(f"several odometry topics ({_counts(topics, found)}), used {found[0]}")
    return found[0]


def _pick_ranges(
    path: Path, topics: Mapping[str, TopicInfo], wanted: Any, notes: list[str]
) -> tuple[tuple[str, ...], str]:
    if wanted is not None:
        names = [wanted] if isinstance(wanted, str) else list(wanted)
        chosen = tuple(_check_override(path, topics, str(n), (LASER_SCAN, RANGE)) for n in names)
        kinds = {topics[n].msgtype for n in chosen}
        if len(kinds) != 1:
            msg = f"{path}: topic override: range topics mix laser and sonar ({', '.join(chosen)})"
            raise LogError(msg)
        return chosen, "laser" if kinds == {LASER_SCAN} else "sonar"
    lasers, sonars = _of_type(topics, LASER_SCAN), sorted(_of_type(topics, RANGE))
    if not lasers and not sonars:
        msg = f"{path}: no range data: no {LASER_SCAN} or {RANGE} topic with messages ({_describe(topics)})"
        raise LogError(msg)
    if not lasers:
        return tuple(sonars), "sonar"
    if len(lasers) > 1:
        notes.append(f"several laser topics ({_counts(topics, lasers)}), used {lasers[0]}")
    if sonars:
        notes.append(f"used the laser {lasers[0]}, left out the sonar topics {', '.join(sonars)}")
    return (lasers[0],), "laser"


def _pick_tf_static(path: Path, topics: Mapping[str, TopicInfo], wanted: Any) -> str | None:
    if wanted is not None:
        return _check_override(path, topics, str(wanted), (TF_MESSAGE,))
    info = topics.get(TF_STATIC)
    return TF_STATIC if info is not None and info.msgtype == TF_MESSAGE and info.count else None


def _counts(topics: Mapping[str, TopicInfo], names: Iterable[str]) -> str:
    return ", ".join(f"{n}: {topics[n].count} messages" for n in names)


# --------------------------------------------------------------------------- the reader


class LogReader:
    """An open log: its container, topics and selection; `messages()` streams its records,
    `columns()` the same records in batches of columns.

    `warnings` and `truncated` describe what was odd about the log; they are complete once
    `messages()` or `columns()` has been read to the end.
    """

    def __init__(
        self,
        path: Path,
        source: Source,
        topics: dict[str, TopicInfo],
        selection: Selection,
        notes: Notes,
    ) -> None:
        """Made by `open_log`, which finds the container and validates the topics first."""
        self.path = path
        self.container = source.container
        self.topics = topics
        self.selection = selection
        self.messages_read = 0
        self._source = source
        self._notes = notes

    @property
    def warnings(self) -> list[str]:
        """What was odd about the log, one line each."""
        return self._notes.warnings

    @property
    def truncated(self) -> bool:
        """Whether the log ended mid-record or unfinished (its prefix is what was read)."""
        return self._notes.truncated

    def messages(self) -> Iterator[LogMessage]:
        """The selected topics' messages as records, in time order; undecodable ones skipped."""
        for topic, msgtype, t_ns, row in self._rows():
            yield LogMessage(topic, t_ns, record_of(msgtype, row))

    def columns(
        self, batch_rows: Mapping[str, int], batch_values: int = 1 << 22, *, bulk: bool = True
    ) -> Iterator[RecordColumns | LogMessage]:
        """The records of `messages()` as columns: the odometry, laser or sonar records of
        one type come as a `RecordColumns` of `batch_rows[type]` rows (message type ->
        rows) as soon as that many are read, or as soon as their list fields hold
        `batch_values` values (a scan of 200,000 beams is 800 kB: memory follows the bytes,
        not the messages), the rest at the end; static transforms, few, come as
        `LogMessage`s. Each type's rows are in time order.

        A plain MCAP file with a whole summary is read in bulk (`pipeline.logs.bulk_columns`)
        unless `bulk` is False: the same batches, a message at a time."""
        plan = self._bulk_plan() if bulk else None
        if plan is not None:
            yield from self._bulk_columns(plan, batch_rows, batch_values)
            return
        kinds = set(self.selection.kinds().values())
        builders = {t: column_builder(t) for t in COLUMN_KINDS if t in kinds}
        limits = {t: max(1, int(batch_rows[t])) for t in builders}
        for topic, msgtype, t_ns, row in self._rows():
            builder = builders.get(msgtype)
            if builder is None:
                yield LogMessage(topic, t_ns, record_of(msgtype, row))
            elif builder.add(topic, t_ns, row) >= limits[msgtype] or builder.values >= batch_values:
                yield builder.take()
        for builder in builders.values():
            if builder.rows:
                yield builder.take()

    def _bulk_plan(self) -> BulkPlan | None:
        """How to read the log in bulk, if it is a plain MCAP file fit for it. The bulk path
        (numba) is imported only here, so that opening a log stays cheap."""
        indexed = self._source.indexed_file() if isinstance(self._source, McapSource) else None
        if indexed is None:
            return None
        from pipeline.logs.mcap_bulk import bulk_plan  # noqa: PLC0415

        return bulk_plan(indexed, self.selection.kinds())

    def _bulk_columns(self, plan: BulkPlan, batch_rows: Mapping[str, int], batch_values: int) -> Iterator[RecordColumns | LogMessage]:
        """`columns` in bulk, with the warnings and the refusal of `_rows`."""
        from pipeline.logs.bulk_columns import bulk_columns  # noqa: PLC0415

        failed = Counter[str]()
        physics = Physics(self.path, dict(plan.kinds))

        def count(rows: int) -> None:
            self.messages_read += rows

        yield from bulk_columns(plan, physics, failed, self._notes, batch_rows, batch_values, count)
        self._notes.warnings.extend(undecoded_warnings(failed))
        self._notes.warnings.extend(physics.warnings())
        physics.refuse_if_too_little()

    def _rows(self) -> Iterator[tuple[str, str, int, Row]]:
        """(topic, message type, t_ns, row) of each selected message that reads and passes
        the checks of `pipeline.logs.physics`, in time order; counts those that do not, for
        `warnings`, and raises LogError at the end if too few passed.

        A row is read straight from the bytes where the source has a fast reader and it
        accepts them, else from the message the library decodes."""
        kinds = self.selection.kinds()
        failed = Counter[str]()
        physics = Physics(self.path, kinds)
        for item in checked_rows(tie_sorted(self._source.messages(kinds)), kinds, physics, failed):
            self.messages_read += 1
            yield item
        self._notes.warnings.extend(undecoded_warnings(failed))
        self._notes.warnings.extend(physics.warnings())
        physics.refuse_if_too_little()

    def close(self) -> None:
        """Close the underlying files."""
        self._source.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def open_log(path: Path | str, topics: TopicOverride | None = None) -> LogReader:
    """Open a log of any container and choose its topics; every problem is a one-line LogError.

    `topics` overrides the choice by type: `{"odometry": "/wheel_odom", "range": ["/scan"]}`.
    """
    path = Path(path)
    notes = Notes()
    try:
        source = open_source(path, notes)
    except (OSError, LogError) as err:
        raise _explained(path, err, notes) from err
    try:
        found = source.topics()
        selection, chosen = _select(path, found, topics)
        source.check(selection.kinds())
    except (OSError, LogError) as err:
        source.close()
        raise _explained(path, err, notes) from err
    except BaseException:
        source.close()
        raise
    notes.warnings.extend(chosen)
    return LogReader(path, source, found, selection, notes)


def _explained(path: Path, err: OSError | LogError, notes: Notes) -> LogError:
    """One LogError: a system error names the file; a truncated log adds the cut that likely
    caused the error."""
    message = str(err) if isinstance(err, LogError) else f"{path}: cannot read: {err.strerror or one_line(err)}"
    if notes.truncated:
        message += f" [{'; '.join(notes.warnings)}]"
    return LogError(message)


# --------------------------------------------------------------------------- mounts


_Pose = tuple[float, float, float]


def _compose(a: _Pose, b: _Pose) -> _Pose:
    x, y, yaw = a
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * b[0] - s * b[1], y + s * b[0] + c * b[1], math.remainder(yaw + b[2], math.tau)


def _invert(a: _Pose) -> _Pose:
    x, y, yaw = a
    c, s = math.cos(yaw), math.sin(yaw)
    return -c * x - s * y, s * x - c * y, -yaw


def _in_root(frame: str, parents: Mapping[str, Transform]) -> tuple[str, _Pose]:
    """The root of `frame`'s tree and the pose of `frame` in it."""
    pose: _Pose = (0.0, 0.0, 0.0)
    seen = {frame}
    while frame in parents:
        t = parents[frame]
        pose = _compose((t.x_m, t.y_m, t.yaw_rad), pose)
        frame = t.parent_frame.lstrip("/")
        if frame in seen:
            break  # a cycle: stop rather than loop
        seen.add(frame)
    return frame, pose


def resolve_mounts(
    frames: Iterable[str], transforms: Iterable[Transform], base_frame: str = BASE_FRAME
) -> tuple[list[Mount], list[str]]:
    """Each sensor frame's pose in `base_frame`, composing static transform chains.

    A frame with no chain to `base_frame` is assumed at the origin facing forward (source
    "assumed"), with a warning unless it is `base_frame` itself. Returns (mounts, warnings).
    """
    parents = {t.child_frame.lstrip("/"): t for t in transforms}
    known = set(parents) | {t.parent_frame.lstrip("/") for t in parents.values()}
    base_root, base_pose = _in_root(base_frame, parents)
    mounts: list[Mount] = []
    warnings: list[str] = []
    for frame in sorted(set(frames)):
        root, pose = _in_root(frame.lstrip("/"), parents)
        if root == base_root and frame.lstrip("/") in known:
            x, y, yaw = _compose(_invert(base_pose), pose)
            mounts.append(Mount(frame, x, y, yaw, "tf_static"))
            continue
        mounts.append(Mount(frame, 0.0, 0.0, 0.0, "assumed"))
        if frame.lstrip("/") != base_frame:
            warnings.append(f"no {TF_STATIC} transform {base_frame} -> {frame}, assumed at the origin facing forward")
    return mounts, warnings
