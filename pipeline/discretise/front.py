"""The front sensor: what is across the robot's way ahead, per scan."""

from __future__ import annotations

import math

import numpy as np

from pipeline.discretise.openings import size_of
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Report
from pipeline.model.traces import NO_READING

__all__ = ['front_features']


def front_features(
    phi: np.ndarray,
    o_al: np.ndarray,
    o_lat: np.ndarray,
    r: np.ndarray,
    hit: np.ndarray,
    scan: np.ndarray,
    edge_limit_m: np.ndarray,
    st: DiscretiseSettings,
) -> np.ndarray:
    """The front sensor's report per scan, shape (n_scans,).

    Rays ahead (within 60 degrees) say, across the robot's way at depth `front_wall_m`,
    where it is closed (a hit nearer than that) and where open (a ray passing it). Closed
    in front of the robot: `wall`; open in front but closed on both sides of the gap,
    nearer than `edge_limit_m` (left and right, shape (n_scans, 2): the corridor's walls
    less a margin): an opening in a wall ahead (a door), sized by the gap's width; open
    ahead: nothing.
    """
    n_scans = len(edge_limit_m)
    depth, half, width = st.front.front_wall_m, 2.0, st.side.bin_m
    n_bins = int(round(2 * half / width))
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    ahead = np.abs(phi) < math.radians(60)
    al_end = o_al + r * cos_p
    lat_end = o_lat + r * sin_p
    closed = ahead & hit & (al_end > 0.05) & (al_end <= depth + 0.1) & (np.abs(lat_end) < half)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_depth = (depth - o_al) / cos_p
    lat_cross = o_lat + t_depth * sin_p
    opened = ahead & (t_depth > 0) & (t_depth <= r) & (~hit | (r > t_depth + 0.3)) & (np.abs(lat_cross) < half)
    grid = np.zeros((2, n_scans, n_bins))
    for k, (mask, lat) in enumerate(((closed, lat_end), (opened, lat_cross))):
        b = np.clip(((lat[mask] + half) / width).astype(np.int64), 0, n_bins - 1)
        np.add.at(grid[k], (scan[mask], b), 1.0)
    is_closed = (grid[0] > grid[1]) & (grid[0] > 0)
    is_open = grid[1] > grid[0]
    centre = slice(int((half - st.front.front_halfwidth_m) / width), int((half + st.front.front_halfwidth_m) / width) + 1)
    out = np.full(n_scans, NO_READING, dtype=np.int8)
    seen = (grid.sum(axis=0)[:, centre] > 0).any(axis=1)
    shut = is_closed[:, centre].sum(axis=1) > is_open[:, centre].sum(axis=1)
    out[seen] = Report.NOTHING
    out[seen & shut] = Report.WALL
    mid = n_bins // 2
    # the gap's middle: the observed bin nearest straight ahead (a laser's ray straight
    # ahead; a sonar ring's front pair looks a little to either side)
    observed = grid.sum(axis=0) > 0
    nearest = np.argmin(np.where(observed, np.abs(np.arange(n_bins) - mid), n_bins), axis=1)
    middle_open = is_open[np.arange(n_scans), nearest]
    inside = np.maximum(edge_limit_m, 0.0) / width  # in bins
    for k in np.flatnonzero(seen & ~shut & middle_open):
        left = np.flatnonzero(is_closed[k, mid:])
        right = np.flatnonzero(is_closed[k, :mid][::-1])
        if len(left) and len(right) and left[0] < inside[k, 0] and right[0] < inside[k, 1]:
            out[k] = size_of((left[0] + right[0]) * width, st)
    return out
