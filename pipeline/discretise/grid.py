"""The building grid's orientation in the odometry frame: from the walls in laser
scans, or from the headings of straight driving."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.discretise.records import Odometry, RayBatch
from pipeline.discretise.settings import DiscretiseSettings

__all__ = ['GridTrack', 'grid_observations', 'grid_track', 'odometry_grid']


def grid_observations(rays: RayBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orientation of the walls in each laser scan, modulo 90 degrees.

    Returns per scan (time, alpha, resultant): alpha in (-45, 45] degrees is the angle of
    the dominant wall direction in the robot frame (the robot's heading is -alpha off the
    building's grid); the resultant in [0, 1] says how clearly walls line up.
    """
    if not rays.laser or len(rays) == 0:
        empty = np.zeros(0)
        return empty.astype(np.int64), empty, empty
    hit = np.isfinite(rays.range_m)
    px = rays.origin_x_m + rays.range_m * np.cos(rays.angle_rad)
    py = rays.origin_y_m + rays.range_m * np.sin(rays.angle_rad)
    same = (rays.scan[1:] == rays.scan[:-1]) & hit[1:] & hit[:-1]
    dx, dy = px[1:] - px[:-1], py[1:] - py[:-1]
    length = np.hypot(dx, dy)
    ok = same & (length > 0.02) & (length < 0.4) & (rays.range_m[1:] < 10.0)
    beta = np.arctan2(dy, dx)
    z = np.where(ok, length * np.exp(4j * beta), 0)
    scans, first = np.unique(rays.scan, return_index=True)
    index = np.searchsorted(scans, rays.scan[1:])
    zsum = np.zeros(len(scans), dtype=complex)
    wsum = np.zeros(len(scans))
    np.add.at(zsum, index, z)
    np.add.at(wsum, index, np.where(ok, length, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        resultant = np.where(wsum > 0, np.abs(zsum) / wsum, 0.0)
    alpha = np.angle(zsum) / 4.0
    return rays.t_ns[first], alpha, resultant


@dataclass
class GridTrack:
    """The building grid's orientation in the odometry frame, filtered over scans."""

    t_ns: np.ndarray
    g_rad: np.ndarray


def grid_track(
    odometry: Odometry, obs: tuple[np.ndarray, np.ndarray, np.ndarray], settings: DiscretiseSettings
) -> GridTrack | None:
    t, alpha, resultant = obs
    keep = resultant >= settings.motion.grid_min_resultant
    if keep.sum() < 3:
        return None
    t, alpha, resultant = t[keep], alpha[keep], resultant[keep]
    yaw = np.interp(t, odometry.t_ns, odometry.yaw_rad)
    g = yaw + alpha
    z = np.exp(4j * g[0])
    out = np.empty(len(t))
    for k in range(len(t)):  # circular low-pass of the 90-degree-periodic orientation
        z = (1 - settings.motion.grid_gain * resultant[k]) * z + settings.motion.grid_gain * resultant[k] * np.exp(4j * g[k])
        out[k] = np.angle(z) / 4.0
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

