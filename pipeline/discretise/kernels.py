"""Compiled per-beam and per-sample loops of the discretiser: one pass over each scan.

Each kernel does the numeric work of one numpy function of `reference` in a single loop
over the rays (or odometry samples), without the temporaries: the robot's pose in the
segment frame is computed once per distinct ray time (a laser scan's beams share it), the
cosine and sine of a beam's angle once per beam position (the beams of a scanner repeat
from scan to scan), and a ray's direction to the axis by the angle-sum rule from those.
The results agree with the reference to rounding (a few units in the last place); the
reports are identical (tests/discretise/test_reference.py). Evidence goes out as counts;
what the counts mean is decided outside, in plain numpy and Python (`front.front_codes`,
`reports.make_reports`), shared with the reference.

Rays come in time order, the rays of one scan (or sonar round) together, as "shots": a
laser scan (its beams at angle_min + b * increment) or a single sonar reading, each with
its time, origin, range limits and group (scan or round) id; see `records.shots_of`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "expand_scans",
    "ray_poses",
    "scan_features",
    "wall_histogram",
    "evidence_pass",
]

TWO_PI = 2.0 * math.pi
BEAM_CACHE = 4096
"""Beam positions per scan whose direction cosines are remembered."""


@njit(cache=True, nogil=True, error_model="numpy")
def expand_scans(
    counts: np.ndarray,
    t_ns: np.ndarray,
    angle_min_rad: np.ndarray,
    angle_increment_rad: np.ndarray,
    range_min_m: np.ndarray,
    range_max_m: np.ndarray,
    mount_x_m: np.ndarray,
    mount_y_m: np.ndarray,
    mount_yaw_rad: np.ndarray,
    flat_ranges_m: np.ndarray,
    first_id: int,
) -> tuple:
    """Laser scans (per scan, shape (S,); `flat_ranges_m` every beam of every scan in
    order, shape (R,)) -> rays (t_ns, origin x, origin y, angle, range (NaN outside
    [range_min, range_max)), max range, scan id), shapes (R,)."""
    n = len(flat_ranges_m)
    t = np.empty(n, dtype=np.int64)
    ox = np.empty(n)
    oy = np.empty(n)
    angle = np.empty(n)
    rng = np.empty(n)
    rmax = np.empty(n)
    scan = np.empty(n, dtype=np.int64)
    k = 0
    for i in range(len(counts)):
        a0 = np.float64(angle_min_rad[i])
        inc = np.float64(angle_increment_rad[i])
        lo = np.float64(range_min_m[i])
        hi = np.float64(range_max_m[i])
        for beam in range(counts[i]):
            r = np.float64(flat_ranges_m[k])
            t[k] = t_ns[i]
            ox[k] = mount_x_m[i]
            oy[k] = mount_y_m[i]
            angle[k] = (a0 + beam * inc) + mount_yaw_rad[i]
            rng[k] = r if (np.isfinite(r) and r >= lo and r < hi) else np.nan
            rmax[k] = hi
            scan[k] = first_id + i
            k += 1
    return t, ox, oy, angle, rng, rmax, scan


@njit(cache=True, nogil=True, error_model="numpy")
def ray_poses(
    ray_t_ns: np.ndarray,
    odo_t_ns: np.ndarray,
    odo_x_m: np.ndarray,
    odo_y_m: np.ndarray,
    odo_yaw_rad: np.ndarray,
    sample_segment: np.ndarray,
    sample_s_m: np.ndarray,
    sample_ref_rad: np.ndarray,
) -> tuple:
    """The robot at each ray's time in the frame of its segment: segment, s (m along the
    axis) and heading off the axis (rad), shapes (R,), interpolating the odometry."""
    n_rays, n = len(ray_t_ns), len(odo_t_ns)
    seg = np.empty(n_rays, dtype=np.int64)
    s_m = np.empty(n_rays)
    dev = np.empty(n_rays)
    last_t = np.int64(0)
    for k in range(n_rays):
        t = ray_t_ns[k]
        if k > 0 and t == last_t:
            seg[k], s_m[k], dev[k] = seg[k - 1], s_m[k - 1], dev[k - 1]
            continue
        last_t = t
        i = np.searchsorted(odo_t_ns, t, side="right") - 1
        i = min(max(i, 0), n - 1)
        j = min(i + 1, n - 1)
        span = float(odo_t_ns[j] - odo_t_ns[i])
        w = (t - odo_t_ns[i]) / span if span > 0 else 0.0
        w = min(max(w, 0.0), 1.0)
        x = odo_x_m[i] + w * (odo_x_m[j] - odo_x_m[i])
        y = odo_y_m[i] + w * (odo_y_m[j] - odo_y_m[i])
        yaw = odo_yaw_rad[i] + w * (odo_yaw_rad[j] - odo_yaw_rad[i])
        ref = sample_ref_rad[i]
        seg[k] = sample_segment[i]
        s_m[k] = sample_s_m[i] + (x - odo_x_m[i]) * math.cos(ref) + (y - odo_y_m[i]) * math.sin(ref)
        dev[k] = yaw - ref
    return seg, s_m, dev


@njit(cache=True, nogil=True, error_model="numpy")
def _wrap(angle: float) -> float:
    """The angle in (-pi, pi]."""
    while angle > math.pi:
        angle -= TWO_PI
    while angle <= -math.pi:
        angle += TWO_PI
    return angle


@njit(cache=True, nogil=True, error_model="numpy")
def _beam_cos_sin(k: int, run_start: int, angle: float, cache: np.ndarray) -> tuple:
    """cos and sin of ray k's angle, remembered per position in its scan (cache: shape
    (BEAM_CACHE, 3), rows angle, cos, sin)."""
    pos = k - run_start
    if pos < BEAM_CACHE:
        if cache[pos, 0] == angle:
            return cache[pos, 1], cache[pos, 2]
        c, s = math.cos(angle), math.sin(angle)
        cache[pos, 0], cache[pos, 1], cache[pos, 2] = angle, c, s
        return c, s
    return math.cos(angle), math.sin(angle)


def new_beam_cache() -> np.ndarray:
    """An empty cache for `_beam_cos_sin` (NaN angles match nothing)."""
    return np.full((BEAM_CACHE, 3), np.nan)


@njit(cache=True, nogil=True, error_model="numpy")
def _beam(shots: tuple, i: int, b: int, flat_ranges_m: np.ndarray, k: int) -> tuple:
    """Beam b of shot i (ray k of the batch): its angle in the robot frame, its range
    (NaN outside [range_min, range_max)) and the range it stands for when NaN."""
    _, _, _, a0, inc, yaw, lo, hi, rmax, _, _ = shots
    angle = (a0[i] + b * inc[i]) + yaw[i]
    r = np.float64(flat_ranges_m[k])
    if not (np.isfinite(r) and r >= lo[i] and r < hi[i]):
        r = np.float64(np.nan)
    return angle, r, rmax[i]


@njit(cache=True, nogil=True, error_model="numpy")
def scan_features(shots: tuple, flat_ranges_m: np.ndarray, ahead_rad: float, cache: np.ndarray) -> tuple:
    """Per laser scan, in one pass over its beams: the orientation of its walls modulo 90
    degrees (time, alpha, resultant; see `grid.grid_observations`) and the median range
    straight ahead (has-ahead flag, time of its first ray, median), shapes (scans,)."""
    t_ns, origin_x, origin_y, _, _, _, _, _, _, group, counts = shots
    n_shots = len(counts)
    n_scans = 0
    for i in range(n_shots):
        if i == 0 or group[i] != group[i - 1]:
            n_scans += 1
    t_first = np.empty(n_scans, dtype=np.int64)
    alpha = np.zeros(n_scans)
    resultant = np.zeros(n_scans)
    has_ahead = np.zeros(n_scans, dtype=np.bool_)
    ahead_t = np.zeros(n_scans, dtype=np.int64)
    ahead_m = np.zeros(n_scans)
    buffer = np.empty(max(len(flat_ranges_m), 1))
    g, k, run_start = -1, 0, 0
    zr = zi = wsum = 0.0
    n_ahead = 0
    px_prev = py_prev = 0.0
    prev_hit = False
    for i in range(n_shots + 1):
        if i == n_shots or i == 0 or group[i] != group[i - 1]:
            if g >= 0:  # close scan g
                if wsum > 0:
                    resultant[g] = math.hypot(zr, zi) / wsum
                alpha[g] = math.atan2(zi, zr) / 4.0
                if n_ahead > 0:
                    has_ahead[g] = True
                    ahead_m[g] = np.median(buffer[:n_ahead])
            if i == n_shots:
                break
            g += 1
            run_start = k
            t_first[g] = t_ns[i]
            zr = zi = wsum = 0.0
            n_ahead = 0
            prev_hit = False
        for b in range(counts[i]):
            angle, r, _ = _beam(shots, i, b, flat_ranges_m, k)
            hit = np.isfinite(r)
            c, s = _beam_cos_sin(k, run_start, angle, cache)
            px = origin_x[i] + r * c
            py = origin_y[i] + r * s
            if hit and prev_hit:
                dx, dy = px - px_prev, py - py_prev
                length = math.sqrt(dx * dx + dy * dy)
                if length > 0.02 and length < 0.4 and r < 10.0:
                    # length * exp(4i * atan2(dy, dx)), as a power of the unit vector
                    ux, uy = dx / length, dy / length
                    c2, s2 = ux * ux - uy * uy, 2.0 * ux * uy
                    zr += length * (c2 * c2 - s2 * s2)
                    zi += length * (2.0 * c2 * s2)
                    wsum += length
            px_prev, py_prev, prev_hit = px, py, hit
            if hit and abs(_wrap(angle)) <= ahead_rad:
                if n_ahead == 0:
                    ahead_t[g] = t_ns[i]
                buffer[n_ahead] = r + origin_x[i]
                n_ahead += 1
            k += 1
    return t_first, alpha, resultant, has_ahead, ahead_t, ahead_m


@njit(cache=True, nogil=True, error_model="numpy")
def wall_histogram(
    shots: tuple,
    flat_ranges_m: np.ndarray,
    seg: np.ndarray,
    dev: np.ndarray,
    axis_tolerance_rad: float,
    perpendicular_rad: float,
    along_m: float,
    edges_m: np.ndarray,
    hist: np.ndarray,
    cache: np.ndarray,
) -> None:
    """Count, per segment, side and lateral-distance bin (`hist`: shape (segments, 2,
    len(edges_m) - 1)), the hits of rays near-perpendicular to the axis within `along_m`
    along, taken on the axis. seg, dev: the robot per shot (`ray_poses`)."""
    _, origin_x, origin_y, _, _, _, _, _, _, group, counts = shots
    quarter = 0.5 * math.pi
    top = edges_m[-1]
    k, run_start = 0, 0
    for i in range(len(counts)):
        if i == 0 or group[i] != group[i - 1]:
            run_start = k
        d = dev[i]
        if abs(d) > axis_tolerance_rad:
            k += counts[i]
            continue
        cd, sd = math.cos(d), math.sin(d)
        o_al = origin_x[i] * cd - origin_y[i] * sd
        o_lat = origin_x[i] * sd + origin_y[i] * cd
        for b in range(counts[i]):
            angle, r, _ = _beam(shots, i, b, flat_ranges_m, k)
            if np.isfinite(r):
                phi = _wrap(angle + d)
                if abs(abs(phi) - quarter) < perpendicular_rad:
                    ca, sa = _beam_cos_sin(k, run_start, angle, cache)
                    al = o_al + r * (ca * cd - sa * sd)
                    lat = o_lat + r * (sa * cd + ca * sd)
                    if abs(al) < along_m and abs(lat) < top:
                        side = 0 if lat > 0 else 1
                        j = np.searchsorted(edges_m, abs(lat), side="right") - 1
                        j = min(max(j, 0), len(edges_m) - 2)
                        hist[seg[i], side, j] += 1.0
            k += 1


@njit(cache=True, nogil=True, error_model="numpy")
def evidence_pass(
    shots: tuple,
    flat_ranges_m: np.ndarray,
    seg: np.ndarray,
    s_m: np.ndarray,
    dev: np.ndarray,
    laser: bool,
    axis_tolerance_rad: float,
    side_min_rad: float,
    side_max_rad: float,
    open_margin_m: float,
    reach_m: float,
    bin_m: float,
    sonar_open_sin: float,
    front_wall_m: float,
    ahead_rad: float,
    front_half_m: float,
    n_front_bins: int,
    s_lo: np.ndarray,
    n_bins: np.ndarray,
    offset: np.ndarray,
    wall_m: np.ndarray,
    open_count: np.ndarray,
    closed_count: np.ndarray,
    cache: np.ndarray,
) -> tuple:
    """One pass over a batch of shots: open and closed counts beside the way (added to
    `open_count`, `closed_count`: shape (2, bins)) and, per scan and segment ("group": a
    sonar round cut where a turn starts a new segment), the front grid of closed and open
    counts across the way at `front_wall_m` (shape (2, groups, n_front_bins)).

    seg, s_m, dev: the robot per shot (`ray_poses`). Returns each group's first shot,
    shape (G,), and the grid. A group's rays are placed as seen from its first shot.
    """
    _, origin_x, origin_y, _, _, _, _, _, _, group, counts = shots
    n_shots = len(counts)
    n_groups = 0
    for i in range(n_shots):
        if i == 0 or group[i] != group[i - 1] or seg[i] != seg[i - 1]:
            n_groups += 1
    first = np.empty(n_groups, dtype=np.int64)
    grid = np.zeros((2, n_groups, n_front_bins))
    g, k, run_start = -1, 0, 0
    for i in range(n_shots):
        if i == 0 or group[i] != group[i - 1]:
            run_start = k
        if i == 0 or group[i] != group[i - 1] or seg[i] != seg[i - 1]:
            g += 1
            first[g] = i
        d = dev[i]
        on_axis = abs(d) <= axis_tolerance_rad
        if not on_axis and abs(dev[first[g]]) > axis_tolerance_rad:
            k += counts[i]
            continue  # neither side evidence nor a front report that is kept
        cd, sd = math.cos(d), math.sin(d)
        o_al = origin_x[i] * cd - origin_y[i] * sd
        o_lat = origin_x[i] * sd + origin_y[i] * cd
        o_al_front = o_al + (s_m[i] - s_m[first[g]])
        sk = seg[i]
        for b in range(counts[i]):
            angle, range_m, max_range_m = _beam(shots, i, b, flat_ranges_m, k)
            ca, sa = _beam_cos_sin(k, run_start, angle, cache)
            k += 1
            phi = _wrap(angle + d)
            cos_p = ca * cd - sa * sd
            sin_p = sa * cd + ca * sd
            hit = np.isfinite(range_m)
            r = range_m if hit else max_range_m
            # beside the way
            a = abs(phi)
            if on_axis and a >= side_min_rad and a <= side_max_rad:
                side = 0 if phi > 0 else 1
                sign = 1.0 if side == 0 else -1.0
                depth = wall_m[sk, side] + open_margin_m
                al_end = o_al + r * cos_p
                lat_abs = sign * (o_lat + r * sin_p)
                s_side = np.nan
                target = closed_count
                if hit and lat_abs < depth - 0.05 and lat_abs > 0.05 and abs(al_end) <= reach_m:
                    s_side = s_m[i] + al_end
                else:
                    t_cross = (depth - sign * o_lat) / abs(sin_p)
                    al_cross = o_al + t_cross * cos_p
                    if (
                        t_cross > 0
                        and t_cross <= r
                        and (not hit or lat_abs > depth + 0.05)
                        and abs(al_cross) <= reach_m
                        and (laser or abs(cos_p) <= sonar_open_sin)
                    ):
                        s_side = s_m[i] + al_cross
                        target = open_count
                if not np.isnan(s_side):
                    j = int(math.floor((s_side - s_lo[sk]) / bin_m))
                    j = min(max(j, 0), n_bins[sk] - 1)
                    target[side, offset[sk] + j] += 1.0
            # ahead, from where the group's first shot was taken
            if a < ahead_rad:
                al_end = o_al_front + r * cos_p
                lat_end = o_lat + r * sin_p
                if hit and al_end > 0.05 and al_end <= front_wall_m + 0.1 and abs(lat_end) < front_half_m:
                    j = min(max(int((lat_end + front_half_m) / bin_m), 0), n_front_bins - 1)
                    grid[0, g, j] += 1.0
                t_depth = (front_wall_m - o_al_front) / cos_p
                lat_cross = o_lat + t_depth * sin_p
                if (
                    t_depth > 0
                    and t_depth <= r
                    and (not hit or r > t_depth + 0.3)
                    and abs(lat_cross) < front_half_m
                ):
                    j = min(max(int((lat_cross + front_half_m) / bin_m), 0), n_front_bins - 1)
                    grid[1, g, j] += 1.0
    return first, grid
