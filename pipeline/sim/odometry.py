"""Wheel odometry: the robot's own estimate of its pose, from noisy wheel increments.

The errors (`pipeline.sim.robot.OdometryErrors`) act on each wheel's increment between
consecutive samples, as on a real encoder: a scale error on both, a radius imbalance that
drifts the heading per metre, a wheel base the firmware gets wrong, and random jitter.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.sim.frames import wrap_angle
from pipeline.sim.motion import Trajectory, pose_at
from pipeline.sim.robot import RobotModel

__all__ = ["OdometryState", "OdometrySamples", "sample_times", "start_odometry", "odometry_samples"]


def sample_times(start_ns: int, stop_ns: int, period_ns: int, origin_ns: int = 0) -> np.ndarray:
    """The times `origin_ns + k * period_ns` in [start_ns, stop_ns), int64, shape (n,)."""
    first = -(-(start_ns - origin_ns) // period_ns)
    last = -(-(stop_ns - origin_ns) // period_ns)
    return origin_ns + np.arange(first, last, dtype=np.int64) * period_ns


@dataclass(frozen=True)
class OdometryState:
    """What odometry carries from one sample to the next: the true distance and unwrapped
    yaw at the last sample, and the estimated pose in the odometry frame."""

    t_ns: int
    s_m: float
    yaw_true_rad: float
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class OdometrySamples:
    """Odometry messages, shapes (n,): pose in the odometry frame (yaw wrapped), twist."""

    t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    vx_mps: np.ndarray
    wz_radps: np.ndarray

    def __len__(self) -> int:
        return len(self.t_ns)


def start_odometry(t_ns: int, yaw_true_rad: float) -> OdometryState:
    """Odometry before the first sample: at the origin of its frame, facing +x."""
    return OdometryState(t_ns=t_ns, s_m=0.0, yaw_true_rad=yaw_true_rad)


def odometry_samples(
    traj: Trajectory,
    t_ns: np.ndarray,
    state: OdometryState,
    robot: RobotModel,
    rng: np.random.Generator,
) -> tuple[OdometrySamples, OdometryState]:
    """Odometry at times `t_ns` (inside the chunk, after `state.t_ns`), from noisy wheel
    increments between consecutive samples; returns the samples and the state after them."""
    t = np.asarray(t_ns, dtype=np.int64)
    if len(t) == 0:
        empty = np.empty(0)
        return OdometrySamples(t, empty, empty, empty, empty, empty), state
    _, _, yaw_true, s_true = pose_at(traj, t)
    ds = np.diff(s_true, prepend=state.s_m)
    dyaw = np.diff(yaw_true, prepend=state.yaw_true_rad)
    e, b = robot.errors, robot.wheel_base_m
    left, right = ds - b / 2 * dyaw, ds + b / 2 * dyaw
    unequal = e.yaw_bias_rad_per_m * b / (2 * (1 + e.turn_scale))  # wheel radius imbalance
    noise = rng.standard_normal((2, len(t))) * e.wheel_noise_m
    left_m = left * (1 + e.scale) * (1 - unequal) + noise[0] * np.sqrt(np.abs(left))
    right_m = right * (1 + e.scale) * (1 + unequal) + noise[1] * np.sqrt(np.abs(right))
    base_m = b * (1 + e.scale) / (1 + e.turn_scale)  # the wheel base the firmware assumes
    ds_m = (left_m + right_m) / 2
    dyaw_m = (right_m - left_m) / base_m
    yaw = state.yaw_rad + np.cumsum(dyaw_m)
    mid = yaw - dyaw_m / 2
    x = state.x_m + np.cumsum(ds_m * np.cos(mid))
    y = state.y_m + np.cumsum(ds_m * np.sin(mid))
    dt = np.diff(t, prepend=state.t_ns) * 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        vx = np.where(dt > 0, ds_m / dt, 0.0)
        wz = np.where(dt > 0, dyaw_m / dt, 0.0)
    samples = OdometrySamples(t, x, y, np.asarray(wrap_angle(yaw)), vx, wz)
    after = replace(
        state,
        t_ns=int(t[-1]),
        s_m=float(s_true[-1]),
        yaw_true_rad=float(yaw_true[-1]),
        x_m=float(x[-1]),
        y_m=float(y[-1]),
        yaw_rad=float(yaw[-1]),
    )
    return samples, after
