"""The sensor interpretation module (paper section 4): odometry and range data -> reports.

Actions. Odometry is integrated along a reference heading, the corridor axis the robot
drives along: a forward report for every metre of progress along it, a turn report when
the heading has left it by more than 60 degrees (the new reference is then 90 degrees
away, so a wide turn or a wobble gives exactly one report, and a turn-around two). At a
turn the progress is rounded to the nearest metre. The reference follows the building's
grid, corridors being straight and perpendicular: with a laser, the orientation of the
walls in each scan (modulo 90 degrees) corrects the odometry's heading drift; without one,
the headings of straight driving over the last and next 30 m do. Before all this, the
odometry's scale error is measured against the range to walls straight ahead
(`odometry_scale`) and corrected.

Features. Every range reading is a ray in the frame of the current straight stretch
("segment": between two turns): position `s` along the axis, offset to the left or right.
Rays to the side say, at positions along the axis, whether the space just beyond the
corridor's wall is closed (a wall) or open. Runs of open positions are openings; their
extent along the axis sizes them (small: a door; medium: a corridor; large: an open
area). Conservative: an opening needs evidence over some distance (a minimum extent) and
is reported once, at the step nearest its middle. A side whose wall is seen all along a
step reports `wall`; without any reading near a step a sensor reports nothing at all
(NO_READING), so sparse or late scans are no evidence rather than false evidence. The
front sensor looks across the robot's way at a node's half width ahead: `wall` when it is
closed in front, an opening sized by its width when a gap in a wall is in front (a door
at the end of a corridor), nothing when the way is open.

Stretches a corridor map cannot explain (rooms, open areas, driving off the axes) are
flagged not `usable`; learning leaves them out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.model.params import Action, Report
from pipeline.model.traces import NO_READING

__all__ = [
    "DiscretiseSettings",
    "Odometry",
    "RayBatch",
    "Motion",
    "Evidence",
    "DiscreteReports",
    "grid_observations",
    "sonar_rounds",
    "segment_motion",
    "accumulate_evidence",
    "make_reports",
    "discretise",
]

QUARTER = math.pi / 2


@dataclass(frozen=True)
class DiscretiseSettings:
    """Thresholds of the sensor interpretation, in metres and radians."""

    step_m: float = 1.0
    turn_rad: float = math.radians(60.0)
    axis_tolerance_rad: float = math.radians(25.0)
    """Scans taken further off the corridor axis (mid-turn) are not used."""
    drift_gain_per_m: float = 0.05
    """Without a grid estimate: how fast the reference follows the heading, per metre."""
    grid_min_resultant: float = 0.35
    grid_gain: float = 0.5
    grid_window_m: float = 30.0
    """Travel over which the odometry's headings estimate the grid (without a laser)."""
    grid_straight_rad_per_m: float = 0.15
    side_min_rad: float = math.radians(20.0)
    open_margin_m: float = 0.4
    """A side is open where rays pass this far beyond the corridor's wall."""
    default_wall_m: float = 1.0
    reach_m: float = 4.0
    bin_m: float = 0.1
    min_opening_m: float = 0.3
    small_max_m: float = 1.4
    medium_max_m: float = 3.2
    attach_m: float = 0.75
    """An opening is reported at a forward step at most this far from its middle."""
    wall_fraction: float = 0.8
    front_halfwidth_m: float = 0.35
    front_wall_m: float = 1.6
    front_match_m: float = 0.7
    sonar_open_rad: float = math.radians(30.0)
    """A sonar's silence is a sign of an opening beside the way only when it faces the
    side within this of square on (further round, a wall reflects its ping away)."""
    edge_margin_m: float = 0.15
    sonar_edge_margin_m: float = 0.3
    """The edges of a door ahead are this much inside the corridor's walls (a sonar places
    an echo anywhere in its cone: its side walls seem nearer than they are)."""
    open_area_m: float = 3.0
    """Steps with nothing closed within this distance on either side are in an open area."""
    open_area_steps: int = 3
    off_axis_steps: int = 2
    calibrate_odometry: bool = True
    """Correct the odometry's scale by the range sensors (see `odometry_scale`)."""
    scale_min_pairs: int = 20
    scale_baseline_m: float = 2.0
    """Readings paired for the scale are this far apart (a longer baseline, less noise)."""
    ahead_rad: float = math.radians(15.0)
    """A sonar facing within this of the robot's front ranges the wall ahead."""


@dataclass(frozen=True)
class Odometry:
    """Odometry samples, time-ordered. Shapes (N,); yaw unwrapped."""

    t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray

    @classmethod
    def from_arrays(
        cls, t_ns: np.typing.ArrayLike, x_m: np.typing.ArrayLike, y_m: np.typing.ArrayLike, yaw_rad: np.typing.ArrayLike
    ) -> Odometry:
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


def _rays_relative(odometry: Odometry, motion: Motion, rays: RayBatch) -> dict[str, np.ndarray]:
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
        ahead = hit & (np.abs(direction) <= settings.ahead_rad)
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


def odometry_scale(
    odometry: Odometry, ahead: tuple[np.ndarray, np.ndarray, np.ndarray], settings: DiscretiseSettings
) -> float:
    """How far the robot really goes per odometry metre, from the range sensors.

    Wheel odometry has a scale error (worn or mis-sized wheels); a laser does not.
    Driving straight at a wall, the range ahead shrinks by the true distance travelled:
    the median of (range decrease) / (odometry distance) over pairs of readings of one
    sensor `scale_baseline_m` apart, without turning in between, is the scale. 1 when
    there are too few such pairs or they disagree.
    """
    t, key, rng = ahead
    if len(t) < 2 or len(odometry) < 2:
        return 1.0
    order = np.lexsort((t, key))
    t, key, rng = t[order], key[order], rng[order]
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(odometry.x_m), np.diff(odometry.y_m)))])
    here = np.interp(t, odometry.t_ns, travelled)
    yaw = np.interp(t, odometry.t_ns, odometry.yaw_rad)
    # pair each reading with the first of the same sensor a baseline further on
    baseline = settings.scale_baseline_m
    later = np.searchsorted(here + 1e9 * key, here + 1e9 * key + baseline)
    later = np.minimum(later, len(t) - 1)
    i = np.arange(len(t))
    progress = here[later] - here[i]
    drop = rng[i] - rng[later]
    use = (
        (key[later] == key)
        & (np.abs(yaw[later] - yaw) < math.radians(2.0))
        & (progress >= baseline)
        & (progress < baseline + 1.0)
        & (rng[later] > 0.5)
        & (np.abs(drop - progress) < 0.2 * progress)
    )
    if use.sum() < settings.scale_min_pairs:
        return 1.0
    ratio = drop[use] / progress[use]
    scale = float(np.median(ratio))
    spread = float(np.median(np.abs(ratio - scale)))
    if spread > 0.05 or not 0.8 < scale < 1.2:
        return 1.0
    return scale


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
class _GridTrack:
    """The building grid's orientation in the odometry frame, filtered over scans."""

    t_ns: np.ndarray
    g_rad: np.ndarray


def _grid_track(
    odometry: Odometry, obs: tuple[np.ndarray, np.ndarray, np.ndarray], settings: DiscretiseSettings
) -> _GridTrack | None:
    t, alpha, resultant = obs
    keep = resultant >= settings.grid_min_resultant
    if keep.sum() < 3:
        return None
    t, alpha, resultant = t[keep], alpha[keep], resultant[keep]
    yaw = np.interp(t, odometry.t_ns, odometry.yaw_rad)
    g = yaw + alpha
    z = np.exp(4j * g[0])
    out = np.empty(len(t))
    for k in range(len(t)):  # circular low-pass of the 90-degree-periodic orientation
        z = (1 - settings.grid_gain * resultant[k]) * z + settings.grid_gain * resultant[k] * np.exp(4j * g[k])
        out[k] = np.angle(z) / 4.0
    return _GridTrack(t, out)


def odometry_grid(odometry: Odometry, settings: DiscretiseSettings) -> _GridTrack | None:
    """The grid's orientation from the odometry alone: robots drive along corridors, so the
    headings of straight driving, weighted by distance and folded modulo 90 degrees, peak
    at the grid. A window of travel around each sample follows the heading drift."""
    if len(odometry) < 2:
        return None
    step = np.hypot(np.diff(odometry.x_m), np.diff(odometry.y_m))
    turn = np.abs(np.diff(odometry.yaw_rad))
    straight = turn <= settings.grid_straight_rad_per_m * np.maximum(step, 1e-9)
    heading = 0.5 * (odometry.yaw_rad[1:] + odometry.yaw_rad[:-1])
    z = np.where(straight, step, 0.0) * np.exp(4j * heading)
    if np.abs(z).sum() == 0:
        return None
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    cz = np.concatenate([[0], np.cumsum(z)])
    lo = np.searchsorted(travelled, travelled - settings.grid_window_m)
    hi = np.searchsorted(travelled, travelled + settings.grid_window_m, side="right")
    hi = np.minimum(hi, len(z))
    window = cz[hi] - cz[np.minimum(lo, hi)]
    return _GridTrack(odometry.t_ns, np.angle(window) / 4.0)


def segment_motion(
    odometry: Odometry, grid: _GridTrack | None, settings: DiscretiseSettings
) -> Motion:
    """Integrate odometry into forward and turn steps along a drift-corrected reference."""
    n = len(odometry)
    sample_segment = np.zeros(n, dtype=np.int64)
    sample_s = np.zeros(n)
    sample_ref = np.zeros(n)
    steps: list[tuple[int, int, int, float, bool]] = []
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
    segment, s, acc = 0, 0.0, 0.0
    off_axis_m = 0.0
    for k in range(n):
        if k > 0:
            dx = odometry.x_m[k] - odometry.x_m[k - 1]
            dy = odometry.y_m[k] - odometry.y_m[k - 1]
            ds = dx * math.cos(ref) + dy * math.sin(ref)
            s += ds
            acc += ds
            dist = math.hypot(dx, dy)
            dev = yaw[k] - ref
            if abs(dev) > settings.axis_tolerance_rad:
                off_axis_m += dist
            while acc >= settings.step_m:
                acc -= settings.step_m
                steps.append((k, Action.FORWARD, segment, s - acc, off_axis_m > 0.5 * settings.step_m))
                off_axis_m = 0.0
            while abs(dev) > settings.turn_rad:
                if acc >= 0.5 * settings.step_m:
                    steps.append((k, Action.FORWARD, segment, s - acc + settings.step_m, False))
                turn = Action.TURN_LEFT if dev > 0 else Action.TURN_RIGHT
                ref += QUARTER if dev > 0 else -QUARTER
                segment += 1
                s, acc = 0.0, 0.0
                steps.append((k, turn, segment, 0.0, False))
                dev = yaw[k] - ref
            if abs(dev) < settings.axis_tolerance_rad:
                if grid_at is not None and have_grid[k]:
                    ref = _snap(ref, grid_at[k])
                elif dist > 0:
                    ref += settings.drift_gain_per_m * dist * dev
        sample_segment[k] = segment
        sample_s[k] = s
        sample_ref[k] = ref
    if acc >= 0.5 * settings.step_m:  # the log ends mid-metre: round as at a turn
        steps.append((n - 1, Action.FORWARD, segment, s - acc + settings.step_m, False))
    return _motion(steps, sample_segment, sample_s, sample_ref, segment + 1, odometry)


def _snap(ref: float, g: float) -> float:
    """The grid direction (g + k * 90 degrees) nearest the reference heading."""
    return g + QUARTER * round((ref - g) / QUARTER)


def _motion(
    steps: list[tuple[int, int, int, float, bool]],
    sample_segment: np.ndarray,
    sample_s: np.ndarray,
    sample_ref: np.ndarray,
    n_segments: int,
    odometry: Odometry | None = None,
) -> Motion:
    k = np.array([st[0] for st in steps], dtype=np.int64)
    t = odometry.t_ns[k] if odometry is not None and len(k) else np.zeros(0, dtype=np.int64)
    return Motion(
        step_t_ns=t,
        step_action=np.array([st[1] for st in steps], dtype=np.int8),
        step_segment=np.array([st[2] for st in steps], dtype=np.int64),
        step_s_m=np.array([st[3] for st in steps], dtype=float),
        step_off_axis=np.array([st[4] for st in steps], dtype=bool),
        sample_segment=sample_segment,
        sample_s_m=sample_s,
        sample_ref_rad=sample_ref,
        n_segments=n_segments,
    )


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
        lo -= settings.reach_m + 1.0
        hi += settings.reach_m + 1.0
        n_bins = np.ceil((hi - lo) / settings.bin_m).astype(np.int64) + 1
        offset = np.concatenate([[0], np.cumsum(n_bins)[:-1]]) if len(n_bins) else np.zeros(0, np.int64)
        total = int(n_bins.sum())
        return cls(
            settings=settings,
            s_lo=lo,
            n_bins=n_bins,
            offset=offset,
            open_count=np.zeros((2, total)),
            closed_count=np.zeros((2, total)),
            wall_m=np.full((motion.n_segments, 2), settings.default_wall_m),
        )

    def bin_index(self, segment: np.ndarray, s: np.ndarray) -> np.ndarray:
        b = np.floor((s - self.s_lo[segment]) / self.settings.bin_m).astype(np.int64)
        b = np.clip(b, 0, self.n_bins[segment] - 1)
        return self.offset[segment] + b


def _side_of(phi: np.ndarray, settings: DiscretiseSettings) -> np.ndarray:
    """0 for rays to the left, 1 to the right, -1 for rays ahead or behind."""
    a = np.abs(phi)
    side = np.where(phi > 0, 0, 1)
    sideways = (a >= settings.side_min_rad) & (a <= math.pi - settings.side_min_rad)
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
        rel = _rays_relative(odometry, motion, rays)
        on_axis = np.abs(rel["dev"]) <= settings.axis_tolerance_rad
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
    return np.where(counts >= 3, wall, settings.default_wall_m)[: motion.n_segments]


def accumulate_evidence(
    odometry: Odometry, motion: Motion, rays: RayBatch, evidence: Evidence
) -> None:
    """Add one batch of rays to the open/closed bins and the front clearances."""
    st = evidence.settings
    if len(rays) == 0:
        return
    rel = _rays_relative(odometry, motion, rays)
    seg, s_r, phi = rel["segment"], rel["s"], rel["phi"]
    on_axis = np.abs(rel["dev"]) <= st.axis_tolerance_rad
    hit = np.isfinite(rays.range_m)
    r = np.where(hit, rays.range_m, rays.max_range_m)
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    al_end = rel["o_al"] + r * cos_p
    lat_end = rel["o_lat"] + r * sin_p

    side = _side_of(phi, st)
    sideways = (side >= 0) & on_axis
    sign = np.where(side == 0, 1.0, -1.0)
    depth = evidence.wall_m[seg, np.maximum(side, 0)] + st.open_margin_m
    lat_abs = sign * lat_end
    closed = sideways & hit & (lat_abs < depth - 0.05) & (lat_abs > 0.05) & (np.abs(al_end) <= st.reach_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cross = (depth - sign * rel["o_lat"]) / np.abs(sin_p)
    al_cross = rel["o_al"] + t_cross * cos_p
    opened = (
        sideways
        & (t_cross > 0)
        & (t_cross <= r)
        & (~hit | (lat_abs > depth + 0.05))
        & (np.abs(al_cross) <= st.reach_m)
    )
    if not rays.laser:  # a sonar meeting a wall aslant hears no echo: no sign of an opening
        opened &= np.abs(cos_p) <= math.sin(st.sonar_open_rad)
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
    margin = st.edge_margin_m if rays.laser else st.sonar_edge_margin_m
    codes = front_features(phi, o_al, rel["o_lat"], r, hit, inverse, walls - margin, st)
    keep = on_axis[first] & (codes != NO_READING)
    evidence.front_segment.append(seg[first][keep])
    evidence.front_s.append(s_r[first][keep])
    evidence.front_code.append(codes[keep])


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
    depth, half, width = st.front_wall_m, 2.0, st.bin_m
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
    centre = slice(int((half - st.front_halfwidth_m) / width), int((half + st.front_halfwidth_m) / width) + 1)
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
            out[k] = _size((left[0] + right[0]) * width, st)
    return out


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


def _openings(open_c: np.ndarray, closed_c: np.ndarray, bin_m: float, min_m: float) -> list[tuple[float, float]]:
    """(start, stop) bin positions of runs of open bins, gaps of unobserved bins allowed."""
    is_open = open_c > closed_c
    is_closed = (closed_c >= open_c) & (closed_c > 0)
    runs: list[tuple[int, int]] = []
    start = None
    last_open = None
    for b in range(len(open_c)):
        if is_open[b]:
            if start is None:
                start = b
            last_open = b
        elif is_closed[b] and start is not None:
            runs.append((start, last_open + 1))
            start = None
        elif start is not None and b - last_open > 3:
            runs.append((start, last_open + 1))
            start = None
    if start is not None:
        runs.append((start, last_open + 1))
    return [(a * bin_m, b * bin_m) for a, b in runs if (b - a) * bin_m >= min_m]


def _size(extent_m: float, settings: DiscretiseSettings) -> int:
    if extent_m <= settings.small_max_m:
        return Report.SMALL
    if extent_m <= settings.medium_max_m:
        return Report.MEDIUM
    return Report.LARGE


def make_reports(motion: Motion, evidence: Evidence) -> DiscreteReports:
    """Assemble each step's front, left and right reports, and its usability."""
    st = evidence.settings
    k = motion.n_steps
    reports = np.full((k, 3), NO_READING, dtype=np.int8)
    # sides: a turn step starts its segment at s = 0, where the robot stands at the node
    for side in (0, 1):
        col = 1 + side
        for seg in range(motion.n_segments):
            lo, n = evidence.offset[seg], evidence.n_bins[seg]
            oc = evidence.open_count[side, lo : lo + n]
            cc = evidence.closed_count[side, lo : lo + n]
            in_seg = np.flatnonzero(motion.step_segment == seg)
            if len(in_seg) == 0:
                continue
            s_steps = motion.step_s_m[in_seg]
            s0 = evidence.s_lo[seg]
            for i, s in zip(in_seg, s_steps):
                a = int(np.floor((s - 0.5 * st.step_m - s0) / st.bin_m))
                b = int(np.ceil((s + 0.5 * st.step_m - s0) / st.bin_m))
                o, c = oc[max(a, 0) : max(b, 0)], cc[max(a, 0) : max(b, 0)]
                observed = (o + c) > 0
                if not len(observed) or observed.mean() < 0.3:
                    continue
                closed_share = (c[observed] > o[observed]).mean()
                reports[i, col] = Report.WALL if closed_share >= st.wall_fraction else Report.NOTHING
            best: dict[int, float] = {}
            for start, stop in _openings(oc, cc, st.bin_m, st.min_opening_m):
                centre = s0 + 0.5 * (start + stop)
                extent = stop - start
                nearest = int(np.argmin(np.abs(s_steps - centre)))
                if abs(s_steps[nearest] - centre) > st.attach_m:
                    continue
                i = int(in_seg[nearest])
                if extent > best.get(i, 0.0):
                    best[i] = extent
                    reports[i, col] = _size(extent, st)
    # front
    if evidence.front_segment:
        fseg = np.concatenate(evidence.front_segment)
        fs = np.concatenate(evidence.front_s)
        fc = np.concatenate(evidence.front_code)
        order = np.lexsort((fs, fseg))
        fseg, fs, fc = fseg[order], fs[order], fc[order]
        for i in range(k):
            seg, s = motion.step_segment[i], motion.step_s_m[i]
            lo, hi = np.searchsorted(fseg, seg), np.searchsorted(fseg, seg, side="right")
            if lo == hi:
                continue
            d = np.abs(fs[lo:hi] - s)
            j = int(np.argmin(d))
            if d[j] <= st.front_match_m:
                reports[i, 0] = fc[lo + j]
    usable = _usable(motion, evidence, reports)
    return DiscreteReports(motion.step_t_ns, motion.step_action, reports, usable)


def _usable(motion: Motion, evidence: Evidence, reports: np.ndarray) -> np.ndarray:
    """Steps a corridor map can explain: not in open areas, not driving off the axes."""
    st = evidence.settings
    k = motion.n_steps
    open_area = np.zeros(k, dtype=bool)
    for i in range(k):
        if motion.step_action[i] != Action.FORWARD:
            continue
        seg, s = motion.step_segment[i], motion.step_s_m[i]
        lo, n = evidence.offset[seg], evidence.n_bins[seg]
        a = max(int((s - 1.0 - evidence.s_lo[seg]) / st.bin_m), 0)
        b = min(int((s + 1.0 - evidence.s_lo[seg]) / st.bin_m), n)
        closed_any = evidence.closed_count[:, lo + a : lo + b].sum(axis=1) > 0
        open_any = evidence.open_count[:, lo + a : lo + b].sum(axis=1) > 0
        far_walls = evidence.wall_m[seg] >= st.open_area_m
        open_area[i] = bool(((~closed_any & open_any) | far_walls).all())
    bad = _runs_at_least(open_area, st.open_area_steps) | _runs_at_least(
        motion.step_off_axis, st.off_axis_steps
    )
    return ~bad


def _runs_at_least(flags: np.ndarray, length: int) -> np.ndarray:
    """Mark runs of True at least `length` long."""
    out = np.zeros_like(flags)
    start = None
    for i, f in enumerate(list(flags) + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            if i - start >= length:
                out[start:i] = True
            start = None
    return out


def discretise(
    odometry: Odometry,
    ray_batches: Sequence[RayBatch] | Callable[[], Iterable[RayBatch]],
    settings: DiscretiseSettings | None = None,
) -> DiscreteReports:
    """Odometry plus range data -> reports. `ray_batches` is read three times: grid
    orientation, wall distances, open/closed evidence; pass a sequence, or a callable that
    returns a fresh iterator each time to stream from disk (a one-shot iterator would be
    used up by the first pass and is refused)."""
    settings = settings or DiscretiseSettings()
    if isinstance(ray_batches, Iterator):
        msg = "ray_batches: an iterator can be read only once; pass a sequence or a callable"
        raise TypeError(msg)

    def batches() -> Iterator[RayBatch]:
        return iter(ray_batches()) if callable(ray_batches) else iter(ray_batches)

    obs, ahead = [], []
    for b in batches():
        obs.append(grid_observations(b))
        ahead.append(ahead_ranges(b, settings))
    scale = 1.0
    if settings.calibrate_odometry and ahead:
        joined = tuple(np.concatenate([a[i] for a in ahead]) for i in range(3))
        scale = odometry_scale(odometry, joined, settings)  # type: ignore[arg-type]
        if scale != 1.0:
            odometry = odometry.scaled(scale)
    grid = None
    if obs:
        t = np.concatenate([o[0] for o in obs])
        grid = _grid_track(
            odometry, (t, np.concatenate([o[1] for o in obs]), np.concatenate([o[2] for o in obs])), settings
        ) if len(t) else None
    if grid is None:
        grid = odometry_grid(odometry, settings)
    motion = segment_motion(odometry, grid, settings)
    evidence = Evidence.for_motion(motion, settings)
    if motion.n_segments:
        evidence.wall_m = wall_distances(odometry, motion, batches(), settings)
        for rays in batches():
            accumulate_evidence(odometry, motion, rays, evidence)
    return replace(make_reports(motion, evidence), odometry_scale=scale)
