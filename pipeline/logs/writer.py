"""Writing robot logs in every container ingest reads: for the simulator and for the tests.

`LogWriter(path, fmt)` streams standard messages (nav_msgs/Odometry, sensor_msgs/LaserScan,
sensor_msgs/Range, tf2_msgs/TFMessage on /tf_static) into

| fmt       | what                                                             |
|-----------|------------------------------------------------------------------|
| `mcap`    | a plain MCAP file: ROS 2 CDR, `ros2msg` schemas (Foxglove reads it) |
| `ros2`    | a ROS 2 bag directory with MCAP storage                          |
| `ros2db3` | a ROS 2 bag directory with sqlite3 storage                       |
| `ros1`    | a ROS 1 bag (format 2.0)                                         |

Header stamps and log times are both `t_ns`. The log is built in a temporary sibling and
renamed over `path` at close, so nobody sees half a log; on an exception the temporary is
removed and whatever was at `path` before is left untouched.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pipeline.errors import LogError
from pipeline.logs.types import LASER_SCAN, ODOMETRY, RANGE, ROS2_STORES, TF_MESSAGE, TF_STATIC
from pipeline.tables import atomic_replace, temporary_dir_beside

__all__ = ["FORMATS", "CONTAINER_OF_FORMAT", "TransformTuple", "LogWriter"]

FORMATS = ("mcap", "ros2", "ros2db3", "ros1")
CONTAINER_OF_FORMAT = {"mcap": "mcap", "ros2": "ros2-mcap", "ros2db3": "ros2-db3", "ros1": "ros1"}

TransformTuple = tuple[str, str, float, float, float]
"""(parent_frame, child_frame, x_m, y_m, yaw_rad): a planar static transform."""

_ROS1_TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms"  # not in rosbags' Noetic store
_CHUNK_BYTES = 1 << 20  # as rosbags' writers: a power cut loses at most about this much


class _Sink(Protocol):
    """A container writer: channels by topic and type, then serialised messages."""

    def add(self, topic: str, msgtype: str) -> Any: ...

    def write(self, channel: Any, t_ns: int, data: bytes) -> None: ...

    def close(self) -> None: ...

    def abort(self) -> None: ...


class _McapSink:
    """A plain MCAP file as `ros2 bag record -s mcap` would write it (uncompressed chunks)."""

    def __init__(self, path: Path, typestore: Typestore) -> None:
        self._file = path.open("xb")
        self._writer = McapWriter(self._file, chunk_size=_CHUNK_BYTES, compression=CompressionType.NONE)
        self._writer.start(profile="ros2", library="growbw")
        self._typestore = typestore
        self._schemas: dict[str, int] = {}
        self._sequence = 0

    def add(self, topic: str, msgtype: str) -> int:
        if msgtype not in self._schemas:
            text, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", text.encode())
        return self._writer.register_channel(topic, "cdr", self._schemas[msgtype])

    def write(self, channel: int, t_ns: int, data: bytes) -> None:
        self._writer.add_message(channel, log_time=t_ns, data=data, publish_time=t_ns, sequence=self._sequence)
        self._sequence += 1

    def close(self) -> None:
        self._writer.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class _Bag2Sink:
    """A ROS 2 bag directory (rosbag2 format 9) with MCAP or sqlite3 storage."""

    def __init__(self, path: Path, typestore: Typestore, storage: StoragePlugin) -> None:
        self._writer = Bag2Writer(path, version=Bag2Writer.VERSION_LATEST, storage_plugin=storage)
        self._writer.open()
        self._typestore = typestore

    def add(self, topic: str, msgtype: str) -> Any:
        return self._writer.add_connection(topic, msgtype, typestore=self._typestore)

    def write(self, channel: Any, t_ns: int, data: bytes) -> None:
        self._writer.write(channel, t_ns, data)

    def close(self) -> None:
        self._writer.close()

    def abort(self) -> None:
        self._writer.abort()


class _Bag1Sink:
    """A ROS 1 bag, uncompressed chunks, `/tf_static` latched as `rosbag record` does."""

    def __init__(self, path: Path, typestore: Typestore) -> None:
        self._writer = Bag1Writer(path)
        self._writer.open()
        self._typestore = typestore

    def add(self, topic: str, msgtype: str) -> Any:
        latching = 1 if topic == TF_STATIC else None
        return self._writer.add_connection(topic, msgtype, typestore=self._typestore, latching=latching)

    def write(self, channel: Any, t_ns: int, data: bytes) -> None:
        self._writer.write(channel, t_ns, data)

    def close(self) -> None:
        self._writer.close()

    def abort(self) -> None:
        if self._writer.bio is not None:
            self._writer.bio.close()


def _quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw about +z."""
    return 0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0)


class _Messages:
    """Builds standard messages with one typestore, filling fields a distribution adds.

    ROS 1 headers have `seq`; `sensor_msgs/Range.variance` exists from ROS 2 Iron on.
    """

    _OPTIONAL = {"seq": 0, "variance": 0.0}

    def __init__(self, typestore: Typestore) -> None:
        self._types = typestore.types

    def make(self, msgtype: str, **values: Any) -> Any:
        cls = self._types[msgtype]
        names = {f.name for f in fields(cls)} - {"__msgtype__"}
        values |= {k: v for k, v in self._OPTIONAL.items() if k in names and k not in values}
        return cls(**values)

    def header(self, t_ns: int, frame_id: str) -> Any:
        stamp = self.make("builtin_interfaces/msg/Time", sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        return self.make("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)

    def vector(self, x: float, y: float, z: float, msgtype: str = "geometry_msgs/msg/Vector3") -> Any:
        return self.make(msgtype, x=float(x), y=float(y), z=float(z))

    def rotation(self, yaw_rad: float) -> Any:
        x, y, z, w = _quaternion(yaw_rad)
        return self.make("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)

    def odometry(self, t_ns: int, pose: tuple[float, float, float], twist: tuple[float, float], frames: tuple[str, str]) -> Any:
        x_m, y_m, yaw_rad = pose
        position = self.vector(x_m, y_m, 0.0, "geometry_msgs/msg/Point")
        geo_pose = self.make("geometry_msgs/msg/Pose", position=position, orientation=self.rotation(yaw_rad))
        geo_twist = self.make(
            "geometry_msgs/msg/Twist", linear=self.vector(twist[0], 0, 0), angular=self.vector(0, 0, twist[1])
        )
        return self.make(
            ODOMETRY,
            header=self.header(t_ns, frames[0]),
            child_frame_id=frames[1],
            pose=self.make("geometry_msgs/msg/PoseWithCovariance", pose=geo_pose, covariance=np.zeros(36)),
            twist=self.make("geometry_msgs/msg/TwistWithCovariance", twist=geo_twist, covariance=np.zeros(36)),
        )

    def transform(self, t_ns: int, t: TransformTuple) -> Any:
        parent, child, x_m, y_m, yaw_rad = t
        geo = self.make(
            "geometry_msgs/msg/Transform", translation=self.vector(x_m, y_m, 0.0), rotation=self.rotation(yaw_rad)
        )
        return self.make(
            "geometry_msgs/msg/TransformStamped", header=self.header(t_ns, parent), child_frame_id=child, transform=geo
        )


@dataclass(frozen=True)
class Marker:
    """A `visualization_msgs/Marker` in the plane: LINE_LIST (points in pairs), SPHERE_LIST
    or TEXT_VIEW_FACING (at the first point); colour (r, g, b, a) in [0, 1]; scale in m."""

    ns: str
    id: int
    kind: str
    points: tuple[tuple[float, float], ...]
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    scale: float = 0.3
    text: str = ""


MARKER_TYPES = {"LINE_LIST": 5, "SPHERE_LIST": 7, "TEXT_VIEW_FACING": 9}
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"


class LogWriter:
    """Streams messages into a new log at `path` in format `fmt` (one of `FORMATS`).

    A context manager: the log appears at `path` when the block ends without an exception.
    `distro` picks the ROS 2 message definitions (default "humble"; "iron" on adds
    `Range.variance`); ROS 1 is always Noetic. All times are int nanoseconds (`t_ns` >= 0).
    """

    def __init__(self, path: Path | str, fmt: str, *, distro: str | None = None) -> None:
        if fmt not in FORMATS:
            msg = f"{path}: unknown log format {fmt!r} (one of {', '.join(FORMATS)})"
            raise LogError(msg)
        self.path = Path(path)
        self.fmt = fmt
        self._typestore = _typestore(self.path, fmt, distro)
        self._messages = _Messages(self._typestore)
        self._serialize = self._typestore.serialize_ros1 if fmt == "ros1" else self._typestore.serialize_cdr
        self._scratch: Path | None = None
        self._sink: _Sink | None = None
        self._channels: dict[str, tuple[str, Any]] = {}

    def open(self) -> LogWriter:
        """Start the log in a temporary sibling of `path`."""
        if self._sink is not None:
            msg = f"{self.path}: log writer already open"
            raise LogError(msg)
        self._scratch = temporary_dir_beside(self.path)
        try:
            self._sink = self._make_sink(self._scratch / self.path.name)
        except BaseException:
            shutil.rmtree(self._scratch, ignore_errors=True)
            raise
        return self

    def _make_sink(self, target: Path) -> _Sink:
        if self.fmt == "mcap":
            return _McapSink(target, self._typestore)
        if self.fmt == "ros1":
            return _Bag1Sink(target, self._typestore)
        storage = StoragePlugin.MCAP if self.fmt == "ros2" else StoragePlugin.SQLITE3
        return _Bag2Sink(target, self._typestore, storage)

    def close(self) -> Path:
        """Finish the log and move it to `path`, replacing what was there; returns `path`."""
        sink, scratch = self._require_open()
        try:
            try:
                sink.close()
            except BaseException:
                sink.abort()
                raise
            atomic_replace(scratch / self.path.name, self.path, scratch)
        finally:
            self._sink = None
            shutil.rmtree(scratch, ignore_errors=True)
        return self.path

    def abort(self) -> None:
        """Discard the log; `path` keeps whatever it held before."""
        if self._sink is None or self._scratch is None:
            return
        try:
            self._sink.abort()
        finally:
            self._sink = None
            shutil.rmtree(self._scratch, ignore_errors=True)

    def __enter__(self) -> LogWriter:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _require_open(self) -> tuple[_Sink, Path]:
        if self._sink is None or self._scratch is None:
            msg = f"{self.path}: log writer is not open (use it as a context manager)"
            raise LogError(msg)
        return self._sink, self._scratch

    def _write(self, topic: str, msgtype: str, t_ns: int, message: Any) -> None:
        sink, _ = self._require_open()
        if t_ns < 0:
            msg = f"{self.path}: t_ns must be >= 0, not {t_ns}"
            raise ValueError(msg)
        known = self._channels.get(topic)
        if known is None:
            known = self._channels[topic] = (msgtype, sink.add(topic, msgtype))
        elif known[0] != msgtype:
            msg = f"{self.path}: topic {topic} is {known[0]}, cannot also write {msgtype}"
            raise ValueError(msg)
        sink.write(known[1], t_ns, bytes(self._serialize(message, msgtype)))

    def odometry(
        self,
        t_ns: int,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        vx_mps: float,
        wz_radps: float,
        topic: str = "/odom",
        frame_id: str = "odom",
        child_frame_id: str = "base_link",
        *,
        stamp_ns: int | None = None,
    ) -> None:
        """A `nav_msgs/Odometry`: planar pose in `frame_id`, forward and turn rates of the body.
        `stamp_ns`: a header stamp other than the log time `t_ns` (a driver's own clock)."""
        stamp = t_ns if stamp_ns is None else stamp_ns
        message = self._messages.odometry(stamp, (x_m, y_m, yaw_rad), (vx_mps, wz_radps), (frame_id, child_frame_id))
        self._write(topic, ODOMETRY, t_ns, message)

    def laser_scan(
        self,
        t_ns: int,
        ranges_m: Sequence[float] | np.ndarray,
        angle_min_rad: float,
        angle_increment_rad: float,
        range_min_m: float,
        range_max_m: float,
        topic: str = "/scan",
        frame_id: str = "laser",
        *,
        stamp_ns: int | None = None,
    ) -> None:
        """A `sensor_msgs/LaserScan`; `ranges_m`: shape (beams,), stored as float32;
        `stamp_ns` as for `odometry`."""
        ranges = np.asarray(ranges_m, dtype=np.float32)
        message = self._messages.make(
            LASER_SCAN,
            header=self._messages.header(t_ns if stamp_ns is None else stamp_ns, frame_id),
            angle_min=float(angle_min_rad),
            angle_max=float(angle_min_rad + angle_increment_rad * max(len(ranges) - 1, 0)),
            angle_increment=float(angle_increment_rad),
            time_increment=0.0,
            scan_time=0.0,
            range_min=float(range_min_m),
            range_max=float(range_max_m),
            ranges=ranges,
            intensities=np.zeros(0, dtype=np.float32),
        )
        self._write(topic, LASER_SCAN, t_ns, message)

    def sonar_range(
        self,
        t_ns: int,
        range_m: float,
        topic: str,
        frame_id: str,
        min_range_m: float,
        max_range_m: float,
        field_of_view_rad: float,
    ) -> None:
        """A `sensor_msgs/Range` from an ultrasound sensor (one topic per sonar)."""
        message = self._messages.make(
            RANGE,
            header=self._messages.header(t_ns, frame_id),
            radiation_type=0,  # ULTRASOUND
            field_of_view=float(field_of_view_rad),
            min_range=float(min_range_m),
            max_range=float(max_range_m),
            range=float(range_m),
        )
        self._write(topic, RANGE, t_ns, message)

    def markers(
        self, t_ns: int, markers: Iterable[Marker], topic: str = "/growbw/map", frame_id: str = "map"
    ) -> None:
        """A `visualization_msgs/MarkerArray`, which Foxglove and RViz draw as a scene."""
        built = []
        for m in markers:
            if m.kind not in MARKER_TYPES:
                msg = f"marker kind {m.kind!r} is not one of {', '.join(MARKER_TYPES)}"
                raise ValueError(msg)
            r, g, b, a = (float(v) for v in m.color)
            color = self._messages.make("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)
            first = m.points[0] if m.points else (0.0, 0.0)
            text = m.kind == "TEXT_VIEW_FACING"
            position = self._messages.vector(*(first if text else (0.0, 0.0)), 0.0, "geometry_msgs/msg/Point")
            pose = self._messages.make("geometry_msgs/msg/Pose", position=position, orientation=self._messages.rotation(0.0))
            built.append(
                self._messages.make(
                    "visualization_msgs/msg/Marker",
                    header=self._messages.header(t_ns, frame_id),
                    ns=m.ns,
                    id=int(m.id),
                    type=MARKER_TYPES[m.kind],
                    action=0,  # ADD
                    pose=pose,
                    scale=self._messages.vector(m.scale, m.scale, m.scale),
                    color=color,
                    lifetime=self._messages.make("builtin_interfaces/msg/Duration", sec=0, nanosec=0),
                    frame_locked=False,
                    points=[] if text else [self._messages.vector(x, y, 0.0, "geometry_msgs/msg/Point") for x, y in m.points],
                    colors=[],
                    texture_resource="",
                    texture=self._messages.make("sensor_msgs/msg/CompressedImage", header=self._messages.header(t_ns, frame_id), format="", data=np.zeros(0, dtype=np.uint8)),
                    uv_coordinates=[],
                    text=m.text,
                    mesh_resource="",
                    mesh_file=self._messages.make("visualization_msgs/msg/MeshFile", filename="", data=np.zeros(0, dtype=np.uint8)),
                    mesh_use_embedded_materials=False,
                )
            )
        self._write(topic, MARKER_ARRAY, t_ns, self._messages.make(MARKER_ARRAY, markers=built))

    def static_transforms(self, t_ns: int, transforms: Iterable[TransformTuple], topic: str = TF_STATIC) -> None:
        """A `tf2_msgs/TFMessage` of planar transforms (parent, child, x_m, y_m, yaw_rad)."""
        stamped = [self._messages.transform(t_ns, t) for t in transforms]
        self._write(topic, TF_MESSAGE, t_ns, self._messages.make(TF_MESSAGE, transforms=stamped))


def _typestore(path: Path, fmt: str, distro: str | None) -> Typestore:
    if fmt == "ros1":
        if distro not in (None, "noetic"):
            msg = f"{path}: ROS 1 logs are written as noetic, not {distro!r}"
            raise LogError(msg)
        typestore = get_typestore(Stores.ROS1_NOETIC)  # a fresh store: registering stays local
        typestore.register(get_types_from_msg(_ROS1_TF_MESSAGE, TF_MESSAGE))
        return typestore
    store = ROS2_STORES.get(distro or "humble")
    if store is None:
        msg = f"{path}: unknown ROS 2 distribution {distro!r} (one of {', '.join(ROS2_STORES)})"
        raise LogError(msg)
    return get_typestore(store)
