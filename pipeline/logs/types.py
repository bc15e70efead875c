"""The well-known names and the record types of robot logs: what every log module shares.

Kept apart from the readers so that the writer (`pipeline.logs.writer`), the container
backends and the public reader (`pipeline.logs.reader`, which re-exports all of this) can use one
set of names and types without importing one another. Magic strings live here too, as in
mcap's `well_known`: detection and the recovery readers must agree on them.

Every time is an int of nanoseconds; every length is in metres, every angle in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from rosbags.typesys import Stores

__all__ = [
    "ODOMETRY",
    "LASER_SCAN",
    "RANGE",
    "TF_MESSAGE",
    "TF_STATIC",
    "BASE_FRAME",
    "CONTAINERS",
    "ROS2_STORES",
    "MCAP_MAGIC",
    "ROS1_MAGIC",
    "SQLITE_MAGIC",
    "BAG_METADATA",
    "OdometrySample",
    "LaserScanRecord",
    "RangeRecord",
    "Transform",
    "StaticTransforms",
    "Record",
    "LogMessage",
    "TopicInfo",
]

# Well-known names, in one place.
ODOMETRY = "nav_msgs/msg/Odometry"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
RANGE = "sensor_msgs/msg/Range"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_STATIC = "/tf_static"
BASE_FRAME = "base_link"
CONTAINERS = ("mcap", "ros2-mcap", "ros2-db3", "ros1")
ROS2_STORES = {s.name.removeprefix("ROS2_").lower(): s for s in Stores if s.name.startswith("ROS2_")}
"""rosbags' typestores of the ROS 2 distributions, by distribution name ("humble", "iron", ...)."""

# The first bytes of each container's files, and the file that makes a ROS 2 bag directory.
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V"
SQLITE_MAGIC = b"SQLite format 3\x00"
BAG_METADATA = "metadata.yaml"


# --------------------------------------------------------------------------- records


@dataclass(frozen=True, slots=True)
class OdometrySample:
    """One `nav_msgs/Odometry`: planar pose in the odometry frame and body velocities."""

    x_m: float
    y_m: float
    yaw_rad: float
    vx_mps: float
    wz_radps: float
    frame_id: str = "odom"
    child_frame_id: str = BASE_FRAME


@dataclass(frozen=True, slots=True, eq=False)
class LaserScanRecord:
    """One `sensor_msgs/LaserScan`; `ranges_m`: shape (beams,), float32, NaN/inf = no return."""

    frame_id: str
    angle_min_rad: float
    angle_increment_rad: float
    range_min_m: float
    range_max_m: float
    ranges_m: np.ndarray = field(repr=False)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LaserScanRecord):
            return NotImplemented
        scalars = ("frame_id", "angle_min_rad", "angle_increment_rad", "range_min_m", "range_max_m")
        return all(getattr(self, n) == getattr(other, n) for n in scalars) and np.array_equal(
            self.ranges_m, other.ranges_m, equal_nan=True
        )

    __hash__ = None


@dataclass(frozen=True, slots=True)
class RangeRecord:
    """One `sensor_msgs/Range` (a sonar echo); outside [min_range_m, max_range_m] is no echo."""

    frame_id: str
    range_m: float
    min_range_m: float
    max_range_m: float
    field_of_view_rad: float


@dataclass(frozen=True, slots=True)
class Transform:
    """A planar rigid transform `parent_frame` -> `child_frame` (z, roll and pitch dropped)."""

    parent_frame: str
    child_frame: str
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class StaticTransforms:
    """One `tf2_msgs/TFMessage` from `/tf_static`."""

    transforms: tuple[Transform, ...]


Record = OdometrySample | LaserScanRecord | RangeRecord | StaticTransforms


class LogMessage(NamedTuple):
    """One decoded message: its topic, its time (int ns) and our record of it."""

    topic: str
    t_ns: int
    record: Record


class TopicInfo(NamedTuple):
    """A topic of a log: its message type (ROS 2 style name) and how many messages it has."""

    msgtype: str
    count: int

