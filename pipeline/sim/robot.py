"""The simulated robot: a differential drive, its wheel odometry's errors, and how it is driven.

Wheel odometry integrates noisy wheel increments (`pipeline.sim.odometry`): a per-robot
scale error, a heading drift per metre (wheels of slightly different radii), a turn scale
error (the wheel base is not quite what the firmware thinks) and random jitter.
`DrivingStyle` says how a person guiding the robot drives it (`pipeline.sim.plans`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["OdometryErrors", "OdometryRanges", "RobotModel", "DrivingStyle", "draw_robot"]


@dataclass(frozen=True)
class OdometryErrors:
    """Systematic and random errors of the wheel odometry of one robot.

    scale: fractional distance error (0.02 reads 2 % long); yaw_bias_rad_per_m: heading
    drift per metre driven; turn_scale: fractional error of rotations; wheel_noise_m:
    standard deviation of each wheel's increment per square root of the metres it turned.
    """

    scale: float = 0.0
    yaw_bias_rad_per_m: float = 0.0
    turn_scale: float = 0.0
    wheel_noise_m: float = 0.0


@dataclass(frozen=True)
class RobotModel:
    """A differential-drive robot: geometry and odometry errors."""

    wheel_base_m: float = 0.4
    radius_m: float = 0.25
    errors: OdometryErrors = OdometryErrors()


def draw_robot(
    rng: np.random.Generator,
    scale: tuple[float, float] = (0.01, 0.03),
    yaw_bias_deg_per_m: tuple[float, float] = (0.1, 0.4),
    turn_scale: tuple[float, float] = (0.005, 0.02),
    wheel_noise_m: float = 0.002,
) -> RobotModel:
    """A robot with odometry errors drawn from the ranges, each with a random sign."""
    sign = rng.choice([-1.0, 1.0], size=3)
    errors = OdometryErrors(
        scale=float(sign[0] * rng.uniform(*scale)),
        yaw_bias_rad_per_m=float(sign[1] * math.radians(rng.uniform(*yaw_bias_deg_per_m))),
        turn_scale=float(sign[2] * rng.uniform(*turn_scale)),
        wheel_noise_m=wheel_noise_m,
    )
    return RobotModel(errors=errors)


@dataclass(frozen=True)
class OdometryRanges:
    """The ranges a robot's odometry errors are drawn from (`draw_robot`)."""

    scale: tuple[float, float] = (0.01, 0.03)
    yaw_bias_deg_per_m: tuple[float, float] = (0.1, 0.4)
    turn_scale: tuple[float, float] = (0.005, 0.02)
    wheel_noise_m: float = 0.002

    def draw(self, rng: np.random.Generator) -> RobotModel:
        """A robot with errors from these ranges."""
        return draw_robot(rng, self.scale, self.yaw_bias_deg_per_m, self.turn_scale, self.wheel_noise_m)


@dataclass(frozen=True)
class DrivingStyle:
    """How the robot is driven: speeds, limits, and how often it does what."""

    speed_mps: tuple[float, float] = (0.3, 0.8)
    accel_mps2: float = 0.5
    turn_rate_radps: float = 1.0
    turn_accel_radps2: float = 2.0
    corner_speed_mps: float = 0.3
    sharp_turn_probability: float = 0.5
    stop_probability: float = 0.12
    stop_s: tuple[float, float] = (1.0, 6.0)
    turn_around_probability: float = 0.08
    turn_around_back_m: tuple[float, float] = (1.0, 4.0)
    speed_change_probability: float = 0.3
    lookahead_m: tuple[float, float] = (0.6, 1.0)
    wobble_m: float = 0.08
    wobble_max_m: float = 0.25
    wobble_time_s: float = 3.0
    heading_error_rad: float = 0.03
    turn_rate_noise_radps: float = 0.03
    settle_s: float = 1.0
    room_visit_probability: float = 0.0
    """Chance, on passing a node with a door, to drive into the room behind it and back."""
    open_visit_probability: float = 0.0
    """Chance, on passing a node with an open area beside it, to wander into the area."""
    visit_points: tuple[int, int] = (1, 3)
    visit_pause_s: tuple[float, float] = (1.0, 6.0)
