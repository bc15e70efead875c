"""The discretiser's inputs and outputs: odometry, rays, motion in steps, reports."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pipeline.discretise.kernels import expand_scans
from pipeline.discretise.time_kernels import ring_rounds

__all__ = [
    "DiscreteReports", "Motion", "Odometry", "RayBatch", "ScanBatch", "Shots", "first_later", "flat_ranges", "shots_of",
    "sonar_rounds",
]


@dataclass(frozen=True)
class Odometry:
    """Odometry samples, time-ordered. Shapes (N,); yaw unwrapped."""

    t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray

    @classmethod
    def from_arrays(cls, t_ns: ArrayLike, x_m: ArrayLike, y_m: ArrayLike, yaw_rad: ArrayLike) -> Odometry:
        t = np.asarray(t_ns, dtype=np.int64)
        order = np.argsort(t, kind="stable")
        return cls(
            t[order],
            np.asarray(x_m, dtype=float)[order],
            np.asarray(y_m, dtype=float)[order],
            np.unwrap(np.asarray(yaw_rad, dtype=float)[order]),
        )

    def __len__(self) -> int:
        return len(self.t_ns)

    def travelled_m(self) -> np.ndarray:
        """Distance driven up to each sample (any direction), shape (N,)."""
        return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(self.x_m), np.diff(self.y_m)))])

    def scaled(self, factor: float) -> Odometry:
        """The same motion with every distance multiplied by `factor`."""
        return Odometry(self.t_ns, self.x_m * factor, self.y_m * factor, self.yaw_rad)


@dataclass(frozen=True)
class RayBatch:
    """Range readings as rays from a sensor on the robot. Shapes (R,).

    origin: the sensor's position in the robot frame (x forward, y left); angle_rad: the
    ray's direction in the robot frame; range_m: NaN where there was no return; scan: rays
    of one scan (or one round of a sonar ring, `sonar_rounds`) share an id, ordered by
    time.
    """

    t_ns: np.ndarray
    origin_x_m: np.ndarray
    origin_y_m: np.ndarray
    angle_rad: np.ndarray
    range_m: np.ndarray
    max_range_m: np.ndarray
    scan: np.ndarray
    laser: bool = True

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True)
class ScanBatch:
    """Laser scans as logged, the compact form of a `RayBatch` (`rays()`): per scan, shapes
    (S,), its time, the scanner's mounting (x, y, yaw in the robot frame), beam angles
    (angle_min + b * increment), valid ranges [range_min, range_max) and beam count; per
    beam, shape (R,), the ranges as logged. Scan ids count from `first_id`."""

    t_ns: np.ndarray
    origin_x_m: np.ndarray
    origin_y_m: np.ndarray
    mount_yaw_rad: np.ndarray
    angle_min_rad: np.ndarray
    angle_increment_rad: np.ndarray
    range_min_m: np.ndarray
    range_max_m: np.ndarray
    counts: np.ndarray
    ranges_m: np.ndarray
    first_id: int = 0
    laser = True

    def __len__(self) -> int:
        return len(self.ranges_m)

    def rays(self) -> RayBatch:
        """Every beam as a ray."""
        t, ox, oy, angle, rng, rmax, scan = expand_scans(
            self.counts, self.t_ns, self.angle_min_rad, self.angle_increment_rad, self.range_min_m,
            self.range_max_m, self.origin_x_m, self.origin_y_m, self.mount_yaw_rad, self.ranges_m, self.first_id,
        )
        return RayBatch(t, ox, oy, angle, rng, rmax, scan, laser=True)


Shots = tuple[np.ndarray, ...]
"""A batch as the kernels read it, per shot (a scan, or one reading): time, origin x and
y, first beam angle, angle increment, mounting yaw, valid range [lo, hi), range standing
for no return, group (scan or round) id, beam count; see `kernels`."""


def shots_of(batch: RayBatch | ScanBatch) -> Shots:
    """The kernels' view of a batch: a scan batch as it is, a ray batch a shot per ray."""
    if isinstance(batch, ScanBatch):
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        return (
            np.ascontiguousarray(batch.t_ns, dtype=np.int64), f(batch.origin_x_m), f(batch.origin_y_m),
            f(batch.angle_min_rad), f(batch.angle_increment_rad), f(batch.mount_yaw_rad),
            f(batch.range_min_m), f(batch.range_max_m), f(batch.range_max_m),
            batch.first_id + np.arange(len(batch.counts), dtype=np.int64),
            np.ascontiguousarray(batch.counts, dtype=np.int64),
        )
    n = len(batch)
    zeros = np.zeros(n)
    return (
        np.ascontiguousarray(batch.t_ns, dtype=np.int64), np.asarray(batch.origin_x_m, dtype=np.float64),
        np.asarray(batch.origin_y_m, dtype=np.float64), np.asarray(batch.angle_rad, dtype=np.float64), zeros, zeros,
        np.full(n, -np.inf), np.full(n, np.inf), np.asarray(batch.max_range_m, dtype=np.float64),
        np.asarray(batch.scan, dtype=np.int64), np.ones(n, dtype=np.int64),
    )


def flat_ranges(batch: RayBatch | ScanBatch) -> np.ndarray:
    """The ranges of a batch's beams in order, as logged (scans) or as given (rays)."""
    return batch.ranges_m if isinstance(batch, ScanBatch) else np.asarray(batch.range_m, dtype=np.float64)


@dataclass(frozen=True)
class Motion:
    """Steps and the segment frame of every odometry sample.

    steps: action, time, segment, progress `s` (m along the segment's axis) and odometer
    (m along the axes since the log's start: `s` that never resets) per step, shapes (K,).
    Per sample (N,): segment, s, reference heading, off-axis flag.
    """

    step_t_ns: np.ndarray
    step_action: np.ndarray
    step_segment: np.ndarray
    step_s_m: np.ndarray
    step_off_axis: np.ndarray
    step_odometer_m: np.ndarray
    sample_segment: np.ndarray
    sample_s_m: np.ndarray
    sample_ref_rad: np.ndarray
    n_segments: int
    segment_odometer_m: np.ndarray | None = None
    """Per segment, the odometer at its start (s = 0), once `corners.corner_odometer` has
    moved the turns to their corners; None before."""

    @property
    def n_steps(self) -> int:
        return len(self.step_t_ns)


@dataclass(frozen=True)
class DiscreteReports:
    """The discretised trace of one log. Shapes (K,) and (K, 3)."""

    t_ns: np.ndarray
    actions: np.ndarray
    reports: np.ndarray
    usable: np.ndarray
    odometry_scale: float = 1.0
    """True metres per odometry metre, as the range sensors measured it (1: not measured)."""
    odometer_m: np.ndarray | None = None
    """Per step, calibrated metres driven along the corridors' axes since the log's start
    (at a turn: where the robot turned)."""
    opening_m: np.ndarray | None = None
    """Per step, the odometer at the middle of the widest side opening wider than a door
    (a corridor's mouth) attached to it; NaN where none (`pipeline.results.fine_lengths`
    places nodes by it)."""

    def __len__(self) -> int:
        return len(self.t_ns)


def first_later(sensor: np.ndarray, travelled_m: np.ndarray, baseline_m: float) -> np.ndarray:
    """For readings sorted by sensor, then time (`travelled_m`: the odometer at each):
    the index of each one's partner, the same sensor's first reading at least
    `baseline_m` of driving later; where there is none, the last reading (of whichever
    sensor: compare the sensors)."""
    key = travelled_m + 1e9 * np.asarray(sensor)
    return np.minimum(np.searchsorted(key, key + baseline_m), len(key) - 1)


def sonar_rounds(sensor: np.ndarray) -> np.ndarray:
    """Time-ordered sonar readings (`sensor`: which transducer, shape (n,)) grouped into
    rounds of the ring, one id each: a round ends where a transducer fires again. A round
    sees across the way as a laser scan does: a door ahead is open to the front sonars
    and closed to the ones beside them."""
    keys, index = np.unique(np.asarray(sensor), return_inverse=True)
    return ring_rounds(index.astype(np.int64).reshape(-1), len(keys))
