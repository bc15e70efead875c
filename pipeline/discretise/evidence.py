"""Rays in the frame of the current straight stretch -> open and closed evidence beside
the way, the corridor's wall distances and what is ahead per scan."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from pipeline.discretise import kernels
from pipeline.discretise.front import AHEAD_RAD, FRONT_HALF_M, front_bins, front_codes
from pipeline.discretise.records import (
    Motion,
    Odometry,
    RayBatch,
    ScanBatch,
    Shots,
    flat_ranges,
    shots_of,
)
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.traces import NO_READING

__all__ = ["Evidence", "accumulate_evidence", "wall_distances", "walls_from_histogram"]


@dataclass
class Evidence:
    """Open and closed evidence per segment, side (0 left, 1 right) and 0.1 m bin of s,
    the corridor's wall distance per segment and side, and each scan's clearance ahead."""

    settings: DiscretiseSettings
    s_lo: np.ndarray
    n_bins: np.ndarray
    offset: np.ndarray
    open_count: np.ndarray
    closed_count: np.ndarray
    wall_m: np.ndarray
    front_segment: list[np.ndarray] = field(default_factory=list)
    front_s: list[np.ndarray] = field(default_factory=list)
    front_code: list[np.ndarray] = field(default_factory=list)

    @classmethod
    def for_motion(cls, motion: Motion, settings: DiscretiseSettings) -> Evidence:
        lo = np.full(motion.n_segments, 0.0)
        hi = np.full(motion.n_segments, 0.0)
        np.minimum.at(lo, motion.sample_segment, motion.sample_s_m)
        np.maximum.at(hi, motion.sample_segment, motion.sample_s_m)
        lo -= settings.side.reach_m + 1.0
        hi += settings.side.reach_m + 1.0
        n_bins = np.ceil((hi - lo) / settings.side.bin_m).astype(np.int64) + 1
        offset = np.concatenate([[0], np.cumsum(n_bins)[:-1]]) if len(n_bins) else np.zeros(0, np.int64)
        total = int(n_bins.sum())
        return cls(
            settings=settings,
            s_lo=lo,
            n_bins=n_bins,
            offset=offset,
            open_count=np.zeros((2, total)),
            closed_count=np.zeros((2, total)),
            wall_m=np.full((motion.n_segments, 2), settings.side.default_wall_m),
        )

    def bin_index(self, segment: np.ndarray, s: np.ndarray) -> np.ndarray:
        b = np.floor((s - self.s_lo[segment]) / self.settings.side.bin_m).astype(np.int64)
        b = np.clip(b, 0, self.n_bins[segment] - 1)
        return self.offset[segment] + b


WALL_EDGES_M = np.arange(0.0, 4.0 + 1e-9, 0.05)
"""Bins of the lateral distance to a wall, for its median."""
PERPENDICULAR_RAD = math.radians(30)
"""Rays within this of square to the axis range the corridor's walls."""
WALL_ALONG_M = 1.5
"""... and only where they meet them within this distance along the axis."""


def walls_from_histogram(hist: np.ndarray, n_segments: int, settings: DiscretiseSettings) -> np.ndarray:
    """The median wall distance per segment and side from counts per lateral bin (shape
    (segments, 2, bins) over `WALL_EDGES_M`); `default_wall_m` with fewer than 3 hits."""
    edges = WALL_EDGES_M
    counts = hist.sum(axis=-1)
    cdf = np.cumsum(hist, axis=-1)
    median_bin = np.argmax(cdf >= 0.5 * counts[..., None], axis=-1)
    wall = edges[median_bin] + 0.025
    return np.where(counts >= 3, wall, settings.side.default_wall_m)[:n_segments]


def _poses(odometry: Odometry, motion: Motion, shots: Shots) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The robot per shot: segment, s and heading off the axis."""
    return kernels.ray_poses(
        shots[0], odometry.t_ns, odometry.x_m, odometry.y_m, odometry.yaw_rad,
        motion.sample_segment, motion.sample_s_m, motion.sample_ref_rad,
    )


def wall_distances(
    odometry: Odometry, motion: Motion, batches: Iterable[RayBatch | ScanBatch], settings: DiscretiseSettings
) -> np.ndarray:
    """The corridor's wall distance per segment and side: the median lateral distance of
    rays hitting near-perpendicular within 1.5 m along. Shape (segments, 2)."""
    hist = np.zeros((max(motion.n_segments, 1), 2, len(WALL_EDGES_M) - 1))
    cache = kernels.new_beam_cache()
    for rays in batches:
        if len(rays) == 0:
            continue
        shots = shots_of(rays)
        seg, _, dev = _poses(odometry, motion, shots)
        kernels.wall_histogram(
            shots, flat_ranges(rays), seg, dev, settings.motion.axis_tolerance_rad, PERPENDICULAR_RAD,
            WALL_ALONG_M, WALL_EDGES_M, hist, cache,
        )
    return walls_from_histogram(hist, motion.n_segments, settings)


def accumulate_evidence(
    odometry: Odometry, motion: Motion, rays: RayBatch | ScanBatch, evidence: Evidence
) -> None:
    """Add one batch of rays to the open/closed bins and the front reports.

    Front: per scan, what is across the robot's way at the depth of a node's half width;
    a sonar ring's round spans some travel (and maybe a turn): each ray is placed as seen
    from where the round began, and a round is cut where a turn starts a new segment.
    """
    st = evidence.settings
    if len(rays) == 0:
        return
    shots = shots_of(rays)
    seg, s_m, dev = _poses(odometry, motion, shots)
    group_key = shots[9] * (motion.n_segments + 1) + seg
    if (np.diff(group_key) < 0).any():  # rays not scan by scan: the reference's grouping
        from pipeline.discretise import reference  # noqa: PLC0415 (it imports this module)

        reference.accumulate_evidence(odometry, motion, rays.rays() if isinstance(rays, ScanBatch) else rays, evidence)
        return
    first, grid = kernels.evidence_pass(
        shots, flat_ranges(rays), seg, s_m, dev, rays.laser,
        st.motion.axis_tolerance_rad, st.side.side_min_rad, math.pi - st.side.side_min_rad,
        st.side.open_margin_m, st.side.reach_m, st.side.bin_m, math.sin(st.side.sonar_open_rad),
        st.front.front_wall_m, AHEAD_RAD, FRONT_HALF_M, front_bins(st),
        evidence.s_lo, evidence.n_bins, evidence.offset, evidence.wall_m,
        evidence.open_count, evidence.closed_count, kernels.new_beam_cache(),
    )
    margin = st.front.edge_margin_m if rays.laser else st.front.sonar_edge_margin_m
    codes = front_codes(grid, evidence.wall_m[seg[first]] - margin, st)
    keep = (np.abs(dev[first]) <= st.motion.axis_tolerance_rad) & (codes != NO_READING)
    evidence.front_segment.append(seg[first][keep])
    evidence.front_s.append(s_m[first][keep])
    evidence.front_code.append(codes[keep])
