"""The discretiser's inputs and outputs: odometry, rays, motion in steps, reports."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.discretise.kernels import ring_rounds

__all__ = ['Odometry', 'RayBatch', 'Motion', 'DiscreteReports', 'sonar_rounds']


@dataclass(frozen=True)
class Odometry:
    """Odometry samples, time-ordered. Shapes (N,); yaw unwrapped."""

    t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray

    @classmethod
    def from_arrays(cls, t_ns, x_m, y_m, yaw_rad) -> Odometry:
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
class Motion:
    """Steps and the segment frame of every odometry sample.

    steps: action, time, segment and progress `s` (m along the segment's axis) per step,
    shapes (K,). Per sample (N,): segment, s, reference heading, off-axis flag.
    """

    step_t_ns: np.ndarray
    step_action: np.ndarray
    step_segment: np.ndarray
    step_s_m: np.ndarray
    step_off_axis: np.ndarray
    sample_segment: np.ndarray
    sample_s_m: np.ndarray
    sample_ref_rad: np.ndarray
    n_segments: int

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

    def __len__(self) -> int:
        return len(self.t_ns)


def sonar_rounds(sensor: np.ndarray) -> np.ndarray:
    """Time-ordered sonar readings (`sensor`: which transducer, shape (n,)) grouped into
    rounds of the ring, one id each: a round ends where a transducer fires again. A round
    sees across the way as a laser scan does: a door ahead is open to the front sonars
    and closed to the ones beside them."""
    keys, index = np.unique(np.asarray(sensor), return_inverse=True)
    return ring_rounds(index.astype(np.int64).reshape(-1), len(keys))
