"""Range sensors of the simulated robot: a planar laser scanner and a ring of sonars.

Both cast rays against the building's walls (`pipeline.sim.rays.cast_rays`) from their mount
on the robot (a pose in `base_link`: x forward, y left, yaw counter-clockwise), many
readings at once.

- Laser: a front-facing scanner, beams `angle_min + i * angle_increment`, Gaussian range
  noise, and dropouts that return NaN (an invalid reading) or +inf (no return, as for a
  beam with nothing within range; REP 117).
- Sonar: each transducer has a cone (about 25 degrees); the echo comes from the nearest
  wall that returns one. A wall hit at more than about 40 degrees from its normal reflects
  the sound away (specular), so that part of the cone sees nothing; when nothing in the
  cone echoes, the reading is the maximum range. Cross-talk from the other transducers
  gives occasional spurious short readings; the range noise grows with the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.sim.geometry import Walls
from pipeline.sim.rays import cast_rays, walls_near

__all__ = [
    "Mount",
    "LaserConfig",
    "SonarRing",
    "sensor_poses",
    "laser_scans",
    "sonar_ranges",
    "echo_probability",
]


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits on the robot: its frame and pose in `base_link` (m, rad)."""

    frame_id: str
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class LaserConfig:
    """A planar laser scanner (sensor_msgs/LaserScan), 10 Hz, 181 beams over 180 degrees."""

    topic: str = "/scan"
    mount: Mount = Mount("laser", 0.15, 0.0, 0.0)
    beams: int = 181
    angle_min_rad: float = -math.pi / 2
    angle_increment_rad: float = math.pi / 180
    range_min_m: float = 0.05
    range_max_m: float = 8.0
    noise_m: float = 0.015
    dropout_probability: float = 0.02
    period_ns: int = 100_000_000
    offset_ns: int = 13_000_000

    @property
    def angles_rad(self) -> np.ndarray:
        """Beam angles in the laser frame, shape (beams,)."""
        return self.angle_min_rad + np.arange(self.beams) * self.angle_increment_rad


@dataclass(frozen=True)
class SonarRing:
    """A Pioneer-like front ring of sonars (sensor_msgs/Range), fired one after another.

    Each cone is `rays_per_cone` rays; a ray that meets a wall echoes with probability
    `echo_probability[0]` up to `specular_deg[0]` from the wall's normal, falling to
    `echo_probability[1]` from `specular_deg[1]` on (per ray, so a cone whose every ray
    grazes a wall sees nothing about 95 % of the time).
    """

    angles_deg: tuple[float, ...] = (-90.0, -50.0, -30.0, -10.0, 10.0, 30.0, 50.0, 90.0)
    radius_m: float = 0.2
    field_of_view_rad: float = math.radians(25.0)
    range_min_m: float = 0.1
    range_max_m: float = 5.0
    rays_per_cone: int = 7
    specular_deg: tuple[float, float] = (35.0, 45.0)
    echo_probability: tuple[float, float] = (0.97, 0.007)
    crosstalk_probability: float = 0.02
    noise_m: float = 0.01
    noise_fraction: float = 0.01
    period_ns: int = 40_000_000
    offset_ns: int = 7_000_000
    dead: tuple[int, ...] = ()
    """Transducers that have failed: they never hear an echo (always the maximum range)."""

    @property
    def mounts(self) -> tuple[Mount, ...]:
        """Mount of each transducer, frames `sonar_0` ... in `angles_deg` order."""
        return tuple(
            Mount(
                f"sonar_{i}",
                self.radius_m * math.cos(math.radians(a)),
                self.radius_m * math.sin(math.radians(a)),
                math.radians(a),
            )
            for i, a in enumerate(self.angles_deg)
        )

    def topic(self, index: int) -> str:
        return f"/sonar/{index}"

    @property
    def ring_period_ns(self) -> int:
        """Time for every transducer to fire once."""
        return self.period_ns * len(self.angles_deg)


def sensor_poses(
    x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, mount_x_m: np.ndarray, mount_y_m: np.ndarray, mount_yaw_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sensor poses in the building frame from robot poses and mounts (broadcast), each (n,)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return x_m + c * mount_x_m - s * mount_y_m, y_m + s * mount_x_m + c * mount_y_m, yaw_rad + mount_yaw_rad


def _cast_batch(
    walls: Walls, ox: np.ndarray, oy: np.ndarray, angle: np.ndarray, max_range_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Cast rays (shape (n, k)) from origins (n,) at angles (n, k), culling far walls."""
    box = (float(ox.min()), float(oy.min()), float(ox.max()), float(oy.max()))
    near = walls_near(walls, box, max_range_m)
    origins = np.repeat(np.column_stack([ox, oy]), angle.shape[1], axis=0)
    directions = np.column_stack([np.cos(angle).ravel(), np.sin(angle).ravel()])
    hits = cast_rays(near, origins, directions, max_range_m)
    return hits.range_m.reshape(angle.shape), hits.cos_incidence.reshape(angle.shape)


def laser_scans(
    walls: Walls,
    x_m: np.ndarray,
    y_m: np.ndarray,
    yaw_rad: np.ndarray,
    config: LaserConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Laser ranges for robot poses (n,): shape (n, beams), float32 (NaN, +inf as above)."""
    m = config.mount
    ox, oy, oyaw = sensor_poses(x_m, y_m, yaw_rad, m.x_m, m.y_m, m.yaw_rad)
    if len(ox) == 0:
        return np.empty((0, config.beams), dtype=np.float32)
    angle = oyaw[:, None] + config.angles_rad[None, :]
    true_m, _ = _cast_batch(walls, ox, oy, angle, config.range_max_m)
    shape = true_m.shape
    ranges = true_m + rng.normal(0.0, config.noise_m, size=shape)
    ranges = np.where(ranges < config.range_min_m, config.range_min_m, ranges)
    ranges[ranges > config.range_max_m] = math.inf
    drop = rng.random(shape)
    ranges[drop < config.dropout_probability / 2] = math.nan
    ranges[(drop >= config.dropout_probability / 2) & (drop < config.dropout_probability)] = math.inf
    return ranges.astype(np.float32)


def echo_probability(incidence_deg: np.ndarray, ring: SonarRing) -> np.ndarray:
    """Probability that a wall hit at `incidence_deg` from its normal echoes back."""
    lo, hi = ring.specular_deg
    p_near, p_far = ring.echo_probability
    frac = np.clip((np.asarray(incidence_deg) - lo) / (hi - lo), 0.0, 1.0)
    return p_near + (p_far - p_near) * frac


def sonar_ranges(
    walls: Walls,
    x_m: np.ndarray,
    y_m: np.ndarray,
    yaw_rad: np.ndarray,
    sonar: np.ndarray,
    ring: SonarRing,
    rng: np.random.Generator,
) -> np.ndarray:
    """One reading per firing: robot poses and the transducer fired, shapes (n,); ranges
    (n,) in [range_min, range_max], the maximum where nothing echoed."""
    mounts = ring.mounts
    sonar = np.asarray(sonar, dtype=np.int64)
    if len(sonar) == 0:
        return np.empty(0)
    mx = np.array([m.x_m for m in mounts])[sonar]
    my = np.array([m.y_m for m in mounts])[sonar]
    myaw = np.array([m.yaw_rad for m in mounts])[sonar]
    ox, oy, oyaw = sensor_poses(x_m, y_m, yaw_rad, mx, my, myaw)
    spread = np.linspace(-ring.field_of_view_rad / 2, ring.field_of_view_rad / 2, ring.rays_per_cone)
    range_m, cos_inc = _cast_batch(walls, ox, oy, oyaw[:, None] + spread[None, :], ring.range_max_m)
    incidence_deg = np.degrees(np.arccos(np.clip(cos_inc, 0.0, 1.0)))
    echoes = rng.random(range_m.shape) < echo_probability(incidence_deg, ring)
    echoes &= np.isfinite(range_m)
    reading = np.where(echoes, range_m, math.inf).min(axis=1)
    reading = np.where(np.isfinite(reading), reading, ring.range_max_m)
    noisy = reading + rng.normal(0.0, 1.0, size=len(reading)) * (ring.noise_m + ring.noise_fraction * reading)
    noisy = np.where(reading >= ring.range_max_m, ring.range_max_m, noisy)
    crosstalk = rng.random(len(reading)) < ring.crosstalk_probability
    short = rng.uniform(ring.range_min_m, np.maximum(reading, ring.range_min_m))
    noisy = np.where(crosstalk, short, noisy)
    if ring.dead:
        noisy = np.where(np.isin(sonar, ring.dead), ring.range_max_m, noisy)
    return np.clip(noisy, ring.range_min_m, ring.range_max_m)
