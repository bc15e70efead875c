"""The front sensor: what is across the robot's way ahead, per scan.

The rays of a scan that look ahead are binned across the way (`FRONT_HALF_M` either side,
bins of `bin_m`) into a grid of closed and open counts, shape (2, n_scans, n_bins): the
compiled kernels and the reference fill it alike; `front_codes` turns it into reports.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.discretise.openings import size_of
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Report
from pipeline.model.traces import NO_READING

__all__ = ["AHEAD_RAD", "FRONT_HALF_M", "front_bins", "front_codes"]

FRONT_HALF_M = 2.0
"""Rays crossing the way further than this to either side are not binned."""
AHEAD_RAD = math.radians(60)
"""Rays within this of the axis look ahead."""


def front_bins(st: DiscretiseSettings) -> int:
    """Bins across the way of the front grid."""
    return int(round(2 * FRONT_HALF_M / st.side.bin_m))


def front_codes(grid: np.ndarray, edge_limit_m: np.ndarray, st: DiscretiseSettings) -> np.ndarray:
    """The front sensor's report per scan, shape (n_scans,), from its grid of closed and
    open counts (shape (2, n_scans, n_bins)).

    Rays ahead (within 60 degrees) say, across the robot's way at depth `front_wall_m`,
    where it is closed (a hit nearer than that) and where open (a ray passing it). Closed
    in front of the robot: `wall`; open in front but closed on both sides of the gap,
    nearer than `edge_limit_m` (left and right, shape (n_scans, 2): the corridor's walls
    less a margin): an opening in a wall ahead (a door), sized by the gap's width; open
    ahead: nothing.
    """
    n_scans = len(edge_limit_m)
    half, width = FRONT_HALF_M, st.side.bin_m
    n_bins = front_bins(st)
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
    # the gap's edges: the nearest closed bins left (from the middle out) and right of it
    to_left, to_right = is_closed[:, mid:], is_closed[:, :mid][:, ::-1]
    left, right = to_left.argmax(axis=1), to_right.argmax(axis=1)
    door = (
        seen & ~shut & middle_open
        & to_left.any(axis=1) & to_right.any(axis=1)
        & (left < inside[:, 0]) & (right < inside[:, 1])
    )
    for k in np.flatnonzero(door):
        out[k] = size_of((left[k] + right[k]) * width, st)
    return out
