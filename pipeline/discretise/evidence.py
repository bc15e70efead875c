"""Rays in the frame of the current straight stretch -> open and closed evidence beside
the way, the corridor's wall distances and what is ahead per scan."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from pipeline.discretise.front import front_features
from pipeline.discretise.motion import QUARTER
from pipeline.discretise.records import Motion, Odometry, RayBatch
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.traces import NO_READING

__all__ = ['Evidence', 'rays_relative', 'wall_distances', 'accumulate_evidence']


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


def rays_relative(odometry: Odometry, motion: Motion, rays: RayBatch) -> dict[str, np.ndarray]:
    """Each ray in the segment frame at its time: segment, s of the robot, the ray's angle
    to the axis (phi), its origin (along, lateral), and whether the robot was on-axis."""
    i = np.clip(np.searchsorted(odometry.t_ns, rays.t_ns, side="right") - 1, 0, len(odometry) - 1)
    j = np.minimum(i + 1, len(odometry) - 1)
    span = (odometry.t_ns[j] - odometry.t_ns[i]).astype(float)
    w = np.where(span > 0, (rays.t_ns - odometry.t_ns[i]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)
    x = odometry.x_m[i] + w * (odometry.x_m[j] - odometry.x_m[i])
    y = odometry.y_m[i] + w * (odometry.y_m[j] - odometry.y_m[i])
    yaw = odometry.yaw_rad[i] + w * (odometry.yaw_rad[j] - odometry.yaw_rad[i])
    ref = motion.sample_ref_rad[i]
    seg = motion.sample_segment[i]
    ux, uy = np.cos(ref), np.sin(ref)
    s = motion.sample_s_m[i] + (x - odometry.x_m[i]) * ux + (y - odometry.y_m[i]) * uy
    dev = yaw - ref
    cy, sy = np.cos(dev), np.sin(dev)
    o_al = rays.origin_x_m * cy - rays.origin_y_m * sy
    o_lat = rays.origin_x_m * sy + rays.origin_y_m * cy
    phi = np.angle(np.exp(1j * (rays.angle_rad + dev)))
    return {
        "segment": seg,
        "s": s,
        "phi": phi,
        "o_al": o_al,
        "o_lat": o_lat,
        "dev": dev,
    }


def _side_of(phi: np.ndarray, settings: DiscretiseSettings) -> np.ndarray:
    """0 for rays to the left, 1 to the right, -1 for rays ahead or behind."""
    a = np.abs(phi)
    side = np.where(phi > 0, 0, 1)
    sideways = (a >= settings.side.side_min_rad) & (a <= math.pi - settings.side.side_min_rad)
    return np.where(sideways, side, -1)


def wall_distances(
    odometry: Odometry, motion: Motion, batches: Iterable[RayBatch], settings: DiscretiseSettings
) -> np.ndarray:
    """The corridor's wall distance per segment and side: the median lateral distance of
    rays hitting near-perpendicular within 1.5 m along. Shape (segments, 2)."""
    edges = np.arange(0.0, 4.0 + 1e-9, 0.05)
    hist = np.zeros((max(motion.n_segments, 1), 2, len(edges) - 1))
    for rays in batches:
        if len(rays) == 0:
            continue
        rel = rays_relative(odometry, motion, rays)
        on_axis = np.abs(rel["dev"]) <= settings.motion.axis_tolerance_rad
        hit = np.isfinite(rays.range_m)
        al = rel["o_al"] + np.nan_to_num(rays.range_m) * np.cos(rel["phi"])
        lat = rel["o_lat"] + np.nan_to_num(rays.range_m) * np.sin(rel["phi"])
        perpendicular = np.abs(np.abs(rel["phi"]) - QUARTER) < math.radians(30)
        use = on_axis & hit & perpendicular & (np.abs(al) < 1.5) & (np.abs(lat) < edges[-1])
        side = np.where(lat > 0, 0, 1)
        b = np.clip(np.searchsorted(edges, np.abs(lat), side="right") - 1, 0, len(edges) - 2)
        np.add.at(hist, (rel["segment"][use], side[use], b[use]), 1.0)
    counts = hist.sum(axis=-1)
    cdf = np.cumsum(hist, axis=-1)
    median_bin = np.argmax(cdf >= 0.5 * counts[..., None], axis=-1)
    wall = edges[median_bin] + 0.025
    return np.where(counts >= 3, wall, settings.side.default_wall_m)[: motion.n_segments]


def accumulate_evidence(
    odometry: Odometry, motion: Motion, rays: RayBatch, evidence: Evidence
) -> None:
    """Add one batch of rays to the open/closed bins and the front clearances."""
    st = evidence.settings
    if len(rays) == 0:
        return
    rel = rays_relative(odometry, motion, rays)
    seg, s_r, phi = rel["segment"], rel["s"], rel["phi"]
    on_axis = np.abs(rel["dev"]) <= st.motion.axis_tolerance_rad
    hit = np.isfinite(rays.range_m)
    r = np.where(hit, rays.range_m, rays.max_range_m)
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    al_end = rel["o_al"] + r * cos_p
    lat_end = rel["o_lat"] + r * sin_p

    side = _side_of(phi, st)
    sideways = (side >= 0) & on_axis
    sign = np.where(side == 0, 1.0, -1.0)
    depth = evidence.wall_m[seg, np.maximum(side, 0)] + st.side.open_margin_m
    lat_abs = sign * lat_end
    closed = sideways & hit & (lat_abs < depth - 0.05) & (lat_abs > 0.05) & (np.abs(al_end) <= st.side.reach_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cross = (depth - sign * rel["o_lat"]) / np.abs(sin_p)
    al_cross = rel["o_al"] + t_cross * cos_p
    opened = (
        sideways
        & (t_cross > 0)
        & (t_cross <= r)
        & (~hit | (lat_abs > depth + 0.05))
        & (np.abs(al_cross) <= st.side.reach_m)
    )
    if not rays.laser:  # a sonar meeting a wall aslant hears no echo: no sign of an opening
        opened &= np.abs(cos_p) <= math.sin(st.side.sonar_open_rad)
    s_side = np.where(closed, s_r + al_end, s_r + al_cross)
    for mask, counts in ((closed, evidence.closed_count), (opened, evidence.open_count)):
        idx = evidence.bin_index(seg[mask], s_side[mask])
        np.add.at(counts, (side[mask], idx), 1.0)

    # front: per scan, what is across the robot's way at the depth of a node's half width;
    # a sonar ring's round spans some travel (and maybe a turn): each ray is placed as seen
    # from where the round began, and a round is cut where a turn starts a new segment
    scan_in_segment = rays.scan.astype(np.int64) * (motion.n_segments + 1) + seg
    _, first, inverse = np.unique(scan_in_segment, return_index=True, return_inverse=True)
    walls = evidence.wall_m[seg[first]]
    o_al = rel["o_al"] + (s_r - s_r[first][inverse])
    margin = st.front.edge_margin_m if rays.laser else st.front.sonar_edge_margin_m
    codes = front_features(phi, o_al, rel["o_lat"], r, hit, inverse, walls - margin, st)
    keep = on_axis[first] & (codes != NO_READING)
    evidence.front_segment.append(seg[first][keep])
    evidence.front_s.append(s_r[first][keep])
    evidence.front_code.append(codes[keep])
