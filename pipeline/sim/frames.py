"""The building frame's conventions: x east, y north, metres; yaws counter-clockwise from +x.

Heading E is yaw 0 and N is yaw pi/2 (the ROS convention); yaws in a trajectory are
unwrapped, and wrapped into [-pi, pi) where a message carries them.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.model.topomap import Heading

__all__ = ["wrap_angle", "yaw_of_heading", "compass_of_yaw"]


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % (2 * math.pi) - math.pi


def yaw_of_heading(heading: Heading) -> float:
    """The yaw (rad, counter-clockwise from east) of a compass heading."""
    dx, dy = heading.unit
    return math.atan2(dy, dx)


def compass_of_yaw(yaw_rad: np.ndarray) -> np.ndarray:
    """The nearest compass heading (`Heading` values, N=0 clockwise) of yaws, same shape."""
    return np.mod(np.rint((math.pi / 2 - np.asarray(yaw_rad)) / (math.pi / 2)), 4).astype(np.int8)
