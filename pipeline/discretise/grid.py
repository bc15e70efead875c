"""The building grid's orientation in the odometry frame: from the walls in laser
scans or along a sonar ring's echoes, or from the headings of straight driving."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from pipeline.discretise import kernels, time_kernels
from pipeline.discretise.records import (
    Odometry,
    RayBatch,
    ScanBatch,
    first_later,
    flat_ranges,
    shots_of,
)
from pipeline.discretise.settings import DiscretiseSettings

__all__ = [
    "GridTrack", "Observations", "grid_observations", "grid_track", "odometry_grid", "scan_features",
    "side_echoes", "sonar_wall_observations", "unwrapped",
]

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
    travelled = odometry.travelled_m()
    cz = np.concatenate([[0], np.cumsum(z)])
    lo = np.searchsorted(travelled, travelled - settings.motion.grid_window_m)
    hi = np.searchsorted(travelled, travelled + settings.motion.grid_window_m, side="right")
    hi = np.minimum(hi, len(z))
    window = cz[hi] - cz[np.minimum(lo, hi)]
    return GridTrack(odometry.t_ns, np.angle(window) / 4.0)


def sonar_wall_observations(
    odometry: Odometry, batches: Iterable[RayBatch], settings: DiscretiseSettings
) -> Observations:
    """The walls' orientation beside the way from a sonar ring, as `grid_observations` has
    it from a laser: the direction from the point of a side-facing sonar's echo to the
    point of the same sonar's first echo `sonar_pair_m[0]` of driving later (both in the
    odometry frame) is the wall's.

    Over the metre or so between two echoes the odometry's heading drifts by a degree or
    two even on a worn robot, where the headings of straight driving drift by tens of
    degrees over the travel it takes to average them (`odometry_grid`). A pair is kept
    when the robot drove at most `sonar_pair_m[1]` between its echoes without turning,
    both are within `sonar_wall_m`, and the range changed no more than driving at 30
    degrees to the wall would change it (more is a door's edge or a corner, not a wall).
    `batches` may be the rays as logged or their `side_echoes` already."""
    m = settings.motion
    echoes = [side_echoes(rays, settings) for rays in batches]
    empty = np.zeros(0)
    if len(odometry) < 2 or sum(len(e) for e in echoes) < 2:
        return empty.astype(np.int64), empty, empty
    t = np.concatenate([e.t_ns for e in echoes])
    ox, oy, a, r = (np.concatenate([getattr(e, f) for e in echoes]) for f in ("origin_x_m", "origin_y_m", "angle_rad", "range_m"))
    _, sonar = np.unique(np.round(np.stack([ox, oy, a], axis=1), 3), axis=0, return_inverse=True)
    sonar = sonar.reshape(-1)
    order = np.lexsort((t, sonar))
    t, ox, oy, a, r, sonar = t[order], ox[order], oy[order], a[order], r[order], sonar[order]
    odometer = np.interp(t, odometry.t_ns, odometry.travelled_m())
    x = np.interp(t, odometry.t_ns, odometry.x_m)
    y = np.interp(t, odometry.t_ns, odometry.y_m)
    yaw = np.interp(t, odometry.t_ns, odometry.yaw_rad)
    lx, ly = ox + r * np.cos(a), oy + r * np.sin(a)
    px, py = x + np.cos(yaw) * lx - np.sin(yaw) * ly, y + np.sin(yaw) * lx + np.cos(yaw) * ly
    lo, hi = m.sonar_pair_m
    j = first_later(sonar, odometer, lo)
    travel = odometer[j] - odometer
    pair = (
        (sonar[j] == sonar) & (travel >= lo) & (travel <= hi)
        & (np.abs(yaw[j] - yaw) <= m.grid_straight_rad_per_m * travel)
        & (np.abs(r[j] - r) <= 0.1 + 0.5 * travel)
    )
    i, j = np.flatnonzero(pair), j[pair]
    wall = np.arctan2(py[j] - py[i], px[j] - px[i])
    alpha = np.angle(np.exp(4j * (wall - 0.5 * (yaw[i] + yaw[j])))) / 4.0
    t_pair = t[j]
    by_time = np.argsort(t_pair, kind="stable")
    return t_pair[by_time], alpha[by_time], np.full(len(by_time), m.sonar_pair_weight)


def side_echoes(rays: RayBatch, settings: DiscretiseSettings) -> RayBatch:
    """The echoes `sonar_wall_observations` uses: from sonars facing the side (within
    `sonar_open_rad` of square on), nearer than `sonar_wall_m`. Small enough to keep from
    the discretiser's first pass over the rays, which then need no pass of their own."""
    a = np.asarray(rays.angle_rad, dtype=float)
    r = np.asarray(rays.range_m, dtype=float)
    keep = np.isfinite(r) & (r < settings.motion.sonar_wall_m) & (np.abs(np.cos(a)) <= math.sin(settings.side.sonar_open_rad))
    return RayBatch(
        np.asarray(rays.t_ns, dtype=np.int64)[keep], np.asarray(rays.origin_x_m, dtype=float)[keep],
        np.asarray(rays.origin_y_m, dtype=float)[keep], a[keep], r[keep],
        np.asarray(rays.max_range_m, dtype=float)[keep], np.asarray(rays.scan)[keep], laser=rays.laser,
    )


def unwrapped(grid: GridTrack | None) -> GridTrack | None:
    """The track with its 90-degree wraps removed, so that interpolating between two
    observations on either side of a wrap stays near both (a worn robot's grid, in its
    odometry's frame, turns through a wrap every few tens of metres)."""
    if grid is None:
        return None
    return GridTrack(grid.t_ns, np.unwrap(grid.g_rad, period=math.pi / 2))
