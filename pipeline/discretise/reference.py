"""The discretiser's numeric passes as numpy over batches of rays: the reference.

This is the implementation the compiled kernels (`kernels`) replaced, kept as it was: the
oracle the kernels are checked against (tests/discretise/test_reference.py: identical
reports on every building, sensor and container) and the baseline of the discretise
benchmark. Only the numeric work lives here; the decisions (`odometry_scale`,
`odometry_grid`, `front_codes`, the turns' corners, the openings' sizes) are shared with
the compiled passes, so a change to how evidence becomes reports applies to both; the
per-step loops of the reports are `reports.make_reports_loops`, in Python.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from pipeline.discretise.discretiser import NumericPasses, discretise
from pipeline.discretise.evidence import Evidence, walls_from_histogram
from pipeline.discretise.front import AHEAD_RAD, FRONT_HALF_M, front_bins, front_codes
from pipeline.discretise.grid import GridTrack, Observations
from pipeline.discretise.motion import QUARTER, _motion, _snap
from pipeline.discretise.records import DiscreteReports, Motion, Odometry, RayBatch
from pipeline.discretise.reports import make_reports_loops
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Action
from pipeline.model.traces import NO_READING

__all__ = ["REFERENCE", "discretise_reference", "sonar_rounds"]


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
    return walls_from_histogram(hist, motion.n_segments, settings)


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
    grid = front_grid(phi, o_al, rel["o_lat"], r, hit, inverse, len(first), st)
    codes = front_codes(grid, walls - margin, st)
    keep = on_axis[first] & (codes != NO_READING)
    evidence.front_segment.append(seg[first][keep])
    evidence.front_s.append(s_r[first][keep])
    evidence.front_code.append(codes[keep])


def front_grid(
    phi: np.ndarray,
    o_al: np.ndarray,
    o_lat: np.ndarray,
    r: np.ndarray,
    hit: np.ndarray,
    scan: np.ndarray,
    n_scans: int,
    st: DiscretiseSettings,
) -> np.ndarray:
    """Closed and open counts across the way at depth `front_wall_m`, per scan and bin,
    shape (2, n_scans, n_bins) (see `front.front_codes`)."""
    depth, half, width = st.front.front_wall_m, FRONT_HALF_M, st.side.bin_m
    n_bins = front_bins(st)
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    ahead = np.abs(phi) < AHEAD_RAD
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
    return grid


def ahead_ranges(rays: RayBatch, settings: DiscretiseSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Readings of the range straight ahead: time, sensor key and range, shapes (n,).

    A laser gives one per scan, the median of its hits within 5 degrees of the robot's
    front (key 0). A sonar facing within `ahead_rad` of the front (a Pioneer ring's pair at
    +-10 degrees) gives each of its readings, keyed by its mounting angle: a wall square
    ahead is inside its cone and echoes from the nearest point, along its normal. What
    else echoes (a door's edge beside the way, a side wall) ranges in a way that does not
    shrink one for one as the robot advances; `odometry_scale` leaves most of it out.
    """
    direction = np.angle(np.exp(1j * rays.angle_rad))
    hit = np.isfinite(rays.range_m)
    if not rays.laser:
        ahead = hit & (np.abs(direction) <= settings.scale.ahead_rad)
        key = np.round(np.degrees(direction[ahead]) * 10).astype(np.int64)
        return rays.t_ns[ahead], key, rays.range_m[ahead] + rays.origin_x_m[ahead]
    ahead = hit & (np.abs(direction) <= math.radians(5.0))
    if not ahead.any():
        empty = np.zeros(0)
        return empty.astype(np.int64), empty.astype(np.int64), empty
    scans = rays.scan[ahead]
    ranges = rays.range_m[ahead] + rays.origin_x_m[ahead]
    uniq, first, inverse = np.unique(scans, return_index=True, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(uniq) + 1))
    median = np.array([np.median(ranges[order][a:b]) for a, b in zip(bounds[:-1], bounds[1:])])
    return rays.t_ns[ahead][first], np.zeros(len(uniq), dtype=np.int64), median


def sonar_rounds(sensor: np.ndarray) -> np.ndarray:
    """Time-ordered sonar readings (`sensor`: which transducer, shape (n,)) grouped into
    rounds of the ring, one id each: a round ends where a transducer fires again. A round
    sees across the way as a laser scan does: a door ahead is open to the front sonars
    and closed to the ones beside them."""
    out = np.empty(len(sensor), dtype=np.int64)
    current: set[int] = set()
    round_id = 0
    for i, key in enumerate(sensor.tolist()):
        if key in current:
            round_id += 1
            current.clear()
        current.add(key)
        out[i] = round_id
    return out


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


def segment_motion(
    odometry: Odometry, grid: GridTrack | None, settings: DiscretiseSettings
) -> Motion:
    """Integrate odometry into forward and turn steps along a drift-corrected reference."""
    n = len(odometry)
    sample_segment = np.zeros(n, dtype=np.int64)
    sample_s = np.zeros(n)
    sample_ref = np.zeros(n)
    steps: list[tuple[int, int, int, float, bool, float]] = []
    if n == 0:
        return _motion(steps, sample_segment, sample_s, sample_ref, 0)
    yaw = odometry.yaw_rad
    ref = yaw[0]
    if grid is not None:
        g0 = np.interp(odometry.t_ns[0], grid.t_ns, grid.g_rad)
        ref = _snap(ref, g0)
    grid_at = (
        np.interp(odometry.t_ns, grid.t_ns, grid.g_rad) if grid is not None else None
    )
    have_grid = (
        (odometry.t_ns >= grid.t_ns[0] - 5_000_000_000) if grid is not None else np.zeros(n, bool)
    )
    segment, s, acc, travel = 0, 0.0, 0.0, 0.0
    off_axis_m = 0.0
    for k in range(n):
        if k > 0:
            dx = odometry.x_m[k] - odometry.x_m[k - 1]
            dy = odometry.y_m[k] - odometry.y_m[k - 1]
            ds = dx * math.cos(ref) + dy * math.sin(ref)
            s += ds
            acc += ds
            travel += ds
            dist = math.hypot(dx, dy)
            dev = yaw[k] - ref
            if abs(dev) > settings.motion.axis_tolerance_rad:
                off_axis_m += dist
            while acc >= settings.motion.step_m:
                acc -= settings.motion.step_m
                steps.append((k, Action.FORWARD, segment, s - acc, off_axis_m > 0.5 * settings.motion.step_m, travel - acc))
                off_axis_m = 0.0
            while abs(dev) > settings.motion.turn_rad:
                if acc >= 0.5 * settings.motion.step_m:
                    steps.append((k, Action.FORWARD, segment, s - acc + settings.motion.step_m, False, travel))
                turn = Action.TURN_LEFT if dev > 0 else Action.TURN_RIGHT
                ref += QUARTER if dev > 0 else -QUARTER
                segment += 1
                s, acc = 0.0, 0.0
                steps.append((k, turn, segment, 0.0, False, travel))
                dev = yaw[k] - ref
            if abs(dev) < settings.motion.axis_tolerance_rad:
                if grid_at is not None and have_grid[k]:
                    ref = _snap(ref, grid_at[k])
                elif dist > 0:
                    ref += settings.motion.drift_gain_per_m * dist * dev
        sample_segment[k] = segment
        sample_s[k] = s
        sample_ref[k] = ref
    if acc >= 0.5 * settings.motion.step_m:  # the log ends mid-metre: round as at a turn
        steps.append((n - 1, Action.FORWARD, segment, s - acc + settings.motion.step_m, False, travel))
    return _motion(steps, sample_segment, sample_s, sample_ref, segment + 1, odometry)


def scan_features(rays: RayBatch, settings: DiscretiseSettings) -> tuple[Observations, Observations]:
    """A batch's grid observations and ranges straight ahead."""
    return grid_observations(rays), ahead_ranges(rays, settings)


REFERENCE = NumericPasses(
    scan_features=scan_features,
    grid_track=grid_track,
    segment_motion=segment_motion,
    wall_distances=wall_distances,
    accumulate_evidence=accumulate_evidence,
    make_reports=make_reports_loops,
)
"""Today's numpy passes, for `discretise(..., passes=REFERENCE)`."""


def discretise_reference(
    odometry: Odometry,
    ray_batches: Sequence[RayBatch] | Callable[[], Iterable[RayBatch]],
    settings: DiscretiseSettings | None = None,
) -> DiscreteReports:
    """`discretise` with the numpy reference passes."""
    return discretise(odometry, ray_batches, settings, passes=REFERENCE)
