"""The building grid's orientation in the odometry frame: from the walls in laser
scans, or from the headings of straight driving."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.discretise import kernels, time_kernels
from pipeline.discretise.records import (
    Odometry,
    RayBatch,
    ScanBatch,
    flat_ranges,
    shots_of,
)
from pipeline.discretise.settings import DiscretiseSettings

__all__ = ["GridTrack", "Observations", "grid_observations", "grid_track", "odometry_grid", "scan_features"]

Observations = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Per scan or reading: time (int ns) and two values, shapes (n,)."""
LASER_AHEAD_RAD = math.radians(5.0)
"""A laser's range straight ahead is the median of its hits within this of the front."""


def scan_features(rays: RayBatch | ScanBatch) -> tuple[Observations, Observations]:
    """A laser batch's grid observations (see `grid_observations`) and ranges straight
    ahead (see `scale.ahead_ranges`), in one compiled pass over its beams."""
    empty = np.zeros(0)
    if len(rays) == 0:
        return (empty.astype(np.int64), empty, empty), (empty.astype(np.int64), empty.astype(np.int64), empty)
    if isinstance(rays, RayBatch) and (np.diff(rays.scan) < 0).any():  # not scan by scan
        from pipeline.discretise import reference  # noqa: PLC0415 (it imports this module)

        return reference.grid_observations(rays), reference.ahead_ranges(rays, DiscretiseSettings())
    t, alpha, resultant, has_ahead, ahead_t, ahead_m = kernels.scan_features(
        shots_of(rays), flat_ranges(rays), LASER_AHEAD_RAD, kernels.new_beam_cache()
    )
    ahead = (ahead_t[has_ahead], np.zeros(int(has_ahead.sum()), dtype=np.int64), ahead_m[has_ahead])
    return (t, alpha, resultant), ahead


def grid_observations(rays: RayBatch | ScanBatch) -> Observations:
    """Orientation of the walls in each laser scan, modulo 90 degrees.

    Returns per scan (time, alpha, resultant): alpha in (-45, 45] degrees is the angle of
    the dominant wall direction in the robot frame (the robot's heading is -alpha off the
    building's grid); the resultant in [0, 1] says how clearly walls line up.
    """
    if not rays.laser or len(rays) == 0:
        empty = np.zeros(0)
        return empty.astype(np.int64), empty, empty
    return scan_features(rays)[0]


@dataclass
class GridTrack:
    """The building grid's orientation in the odometry frame, filtered over scans."""

    t_ns: np.ndarray
    g_rad: np.ndarray


def grid_track(
    odometry: Odometry, obs: tuple[np.ndarray, np.ndarray, np.ndarray], settings: DiscretiseSettings
) -> GridTrack | None:
    """The grid's orientation over time from the scans whose walls line up clearly
    (resultant at least `grid_min_resultant`), low-passed; None with fewer than 3."""
    t, alpha, resultant = obs
    keep = resultant >= settings.motion.grid_min_resultant
    if keep.sum() < 3:
        return None
    t, alpha, resultant = t[keep], alpha[keep], resultant[keep]
    yaw = np.interp(t, odometry.t_ns, odometry.yaw_rad)
    rotor = np.exp(4j * (yaw + alpha))
    out = np.angle(time_kernels.grid_low_pass(rotor, resultant, settings.motion.grid_gain)) / 4.0
    return GridTrack(t, out)


def odometry_grid(odometry: Odometry, settings: DiscretiseSettings) -> GridTrack | None:
    """The grid's orientation from the odometry alone: robots drive along corridors, so the
    headings of straight driving, weighted by distance and folded modulo 90 degrees, peak
    at the grid. A window of travel around each sample follows the heading drift."""
    if len(odometry) < 2:
        return None
    step = np.hypot(np.diff(odometry.x_m), np.diff(odometry.y_m))
    turn = np.abs(np.diff(odometry.yaw_rad))
    straight = turn <= settings.motion.grid_straight_rad_per_m * np.maximum(step, 1e-9)
    heading = 0.5 * (odometry.yaw_rad[1:] + odometry.yaw_rad[:-1])
    z = np.where(straight, step, 0.0) * np.exp(4j * heading)
    if np.abs(z).sum() == 0:
        return None
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    cz = np.concatenate([[0], np.cumsum(z)])
    lo = np.searchsorted(travelled, travelled - settings.motion.grid_window_m)
    hi = np.searchsorted(travelled, travelled + settings.motion.grid_window_m, side="right")
    hi = np.minimum(hi, len(z))
    window = cz[hi] - cz[np.minimum(lo, hi)]
    return GridTrack(odometry.t_ns, np.angle(window) / 4.0)

