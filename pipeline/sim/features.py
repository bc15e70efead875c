"""What real buildings have and their maps leave out: curved corridors, diagonal bends,
open areas at corners, and rooms behind doors (the off-map places, `Region`).

- A curved corridor bows sideways between its end nodes' centres by its sagitta (positive
  to the left of its heading): both walls curve, the width stays, the ends meet the nodes
  straight on. The map still says "straight, this long"; the robot follows the curve.
- A diagonal bend cuts the corner of a node with exactly two perpendicular exits: a
  passage as wide as the narrower corridor joins a point `cut_m` before the node on one
  corridor to the point as far after it on the other, and the outside corner is walled
  off. The robot drives the diagonal and never reaches the node's centre.
- An open area at a corner is a rectangle of free space beside a node, on its sides that
  have no exit and no opening, as big as a lobby: the robot may wander into it.
- A room or alcove is what lies behind a node's opening (`pipeline.sim.openings`).

Free space with polygons (curves, bends) has its walls from shapely's union; a building of
rectangles only keeps `pipeline.sim.geometry.union_boundary`, so the plain buildings are
drawn exactly as before.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.model.topomap import Heading, TopoMap
from pipeline.sim.geometry import Rects, Walls

__all__ = [
    "Region",
    "Bend",
    "REGION_KINDS",
    "centre_offset",
    "curved_corridor",
    "draw_sagittas",
    "draw_bends",
    "draw_open_areas",
    "inside_polygon",
    "rect_polygon",
    "opening_region",
    "polygon_walls",
]

REGION_KINDS = ("room", "alcove", "open", "bend")
"""Kinds of off-map place, as the true route names them."""


@dataclass(frozen=True)
class Region:
    """An off-map place. polygons: its parts (a room and its door passage), each convex,
    counter-clockwise, shape (P, 2); entry_xy: where it is entered from the node (the
    door's centre for a room), shape (2,); inner: a rectangle (xmin, ymin, xmax, ymax)
    inside it where the robot may go (kept clear of the walls by its radius)."""

    kind: str
    name: str
    node: str
    polygons: tuple[np.ndarray, ...]
    entry_xy: np.ndarray
    inner: np.ndarray


@dataclass(frozen=True)
class Bend:
    """A diagonal bend at `node`: the point on each of its two corridors where the
    diagonal passage begins (corridor name -> shape (2,))."""

    node: str
    points: Mapping[str, np.ndarray]


def rect_polygon(rect: np.ndarray) -> np.ndarray:
    """A rectangle (xmin, ymin, xmax, ymax) as its four corners, counter-clockwise, (4, 2)."""
    x0, y0, x1, y1 = (float(v) for v in rect)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def inside_polygon(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Whether points (N, 2) lie in (or on) a convex counter-clockwise polygon (P, 2), (N,)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = polygon, np.roll(polygon, -1, axis=0)
    cross = (b[None, :, 0] - a[None, :, 0]) * (p[:, None, 1] - a[None, :, 1]) - (b[None, :, 1] - a[None, :, 1]) * (
        p[:, None, 0] - a[None, :, 0]
    )
    return np.all(cross >= -1e-9, axis=1)


# --- curved corridors -------------------------------------------------------------------


def centre_offset(sagitta_m: float, length_m: float, t_m: np.ndarray | float) -> np.ndarray:
    """Sideways offset (m, left of the heading) of a curved corridor's centre line at `t_m`
    metres from its start: a half sine wave, zero at both ends."""
    t = np.clip(np.asarray(t_m, dtype=float), 0.0, length_m)
    return sagitta_m * np.sin(math.pi * t / length_m)


def curved_corridor(start: np.ndarray, end: np.ndarray, width_m: float, sagitta_m: float, step_m: float = 0.25) -> np.ndarray:
    """The outline of a curved corridor from centre `start` to centre `end`, shape (P, 2)."""
    chord = np.asarray(end, dtype=float) - np.asarray(start, dtype=float)
    length = float(np.hypot(*chord))
    u = chord / length
    n = np.array([-u[1], u[0]])
    t = np.linspace(0.0, length, max(2, int(math.ceil(length / step_m)) + 1))
    centre = start[None, :] + t[:, None] * u[None, :] + centre_offset(sagitta_m, length, t)[:, None] * n[None, :]
    left = centre + n * width_m / 2
    right = centre - n * width_m / 2
    return np.concatenate([right, left[::-1]])


def draw_sagittas(
    topomap: TopoMap, lengths_m: Mapping[str, int], sagitta_m: tuple[float, float], min_length_m: float, rng: np.random.Generator
) -> dict[str, float]:
    """A sagitta for every corridor at least `min_length_m` long, of random sign."""
    out: dict[str, float] = {}
    for name in topomap.corridors:
        size = float(rng.uniform(*sagitta_m))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if lengths_m[name] >= min_length_m and size > 0:
            out[name] = sign * size
    return out


# --- diagonal bends ---------------------------------------------------------------------


def _corner_exits(topomap: TopoMap, node: str) -> tuple[str, str] | None:
    """The two corridors of a node with exactly two perpendicular exits and no openings."""
    exits = topomap.exits(node)
    if len(exits) != 2 or topomap.nodes[node].openings:
        return None
    (h1, c1), (h2, c2) = sorted(exits.items())
    return (c1, c2) if (h1 - h2) % 2 == 1 else None


def _unit_away(topomap: TopoMap, corridor: str, node: str) -> np.ndarray:
    """The unit vector from `node` along `corridor`, shape (2,)."""
    c = topomap.corridors[corridor]
    u = np.asarray(c.heading.unit, dtype=float)
    return u if c.start == node else -u


def bend_passage(
    centre: np.ndarray, half: tuple[float, float], u1: np.ndarray, u2: np.ndarray, cut_m: float, width_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The diagonal passage (a rotated rectangle, (4, 2) counter-clockwise) between the
    points `cut_m` along u1 and u2 from a corner's centre, and the outside corner it walls
    off: the part of the box around the corner (the node's rectangle, half sizes `half`,
    and both cut points) beyond the passage's outer edge, (P, 2)."""
    from shapely import Polygon, box  # noqa: PLC0415 (shapely only for buildings with polygons)

    p1, p2 = centre + u1 * cut_m, centre + u2 * cut_m
    d = (p2 - p1) / np.hypot(*(p2 - p1))
    n = np.array([-d[1], d[0]])
    if np.dot(n, centre - p1) < 0:  # n points to the outside corner
        n = -n
    w2 = width_m / 2
    passage = np.array([p1 - n * w2, p2 - n * w2, p2 + n * w2, p1 + n * w2])
    far = 4 * (cut_m + width_m)
    beyond = np.array([p1 + n * w2 - d * far, p2 + n * w2 + d * far, p2 + n * far + d * far, p1 + n * far - d * far])
    corners = np.array([centre - half, centre + half, p1, p2])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    cutoff = Polygon(_ccw(beyond)).intersection(box(lo[0], lo[1], hi[0], hi[1]))
    return _ccw(passage), np.asarray(cutoff.exterior.coords)[:-1]


def _ccw(polygon: np.ndarray) -> np.ndarray:
    x, y = polygon[:, 0], polygon[:, 1]
    area = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return polygon if area > 0 else polygon[::-1].copy()


def draw_bends(
    topomap: TopoMap,
    xy: Mapping[str, np.ndarray],
    half_of: Mapping[str, tuple[float, float]],
    lengths_m: Mapping[str, int],
    width_of: Mapping[str, float],
    probability: float,
    cut_m: tuple[float, float],
    others_of: Mapping[str, Rects],
    clearance_m: float,
    rng: np.random.Generator,
) -> tuple[dict[str, Bend], list[Region], list[np.ndarray]]:
    """Diagonal bends at corner nodes: the bends, their passages as regions, and the
    outside corners they wall off. A bend whose passage would come near `others_of[node]`
    (free space apart from the node and its corridors) is left out."""
    bends: dict[str, Bend] = {}
    regions: list[Region] = []
    cutoffs: list[np.ndarray] = []
    for node in topomap.nodes:
        pair = _corner_exits(topomap, node)
        draw, size = float(rng.random()), float(rng.uniform(*cut_m))
        if pair is None or draw >= probability:
            continue
        c1, c2 = pair
        width = min(width_of[c1], width_of[c2])
        cut = min(size, 0.4 * lengths_m[c1], 0.4 * lengths_m[c2])
        if cut < width:
            continue
        u1, u2 = _unit_away(topomap, c1, node), _unit_away(topomap, c2, node)
        passage, cutoff = bend_passage(xy[node], np.asarray(half_of[node]), u1, u2, cut, width)
        if _near_any(passage, others_of[node], clearance_m):
            continue
        centre = passage.mean(axis=0)
        bends[node] = Bend(node, {c1: xy[node] + u1 * cut, c2: xy[node] + u2 * cut})
        regions.append(Region("bend", f"{node}:bend", node, (passage,), centre, np.concatenate([centre, centre])))
        cutoffs.append(cutoff)
    return bends, regions, cutoffs


def _near_any(polygon: np.ndarray, others: Rects, clearance_m: float, step_m: float = 0.1) -> bool:
    """Whether a convex polygon comes within `clearance_m` of any rectangle (on a grid)."""
    if len(others) == 0:
        return False
    grown = np.asarray(others, dtype=float) + np.array([-1, -1, 1, 1]) * clearance_m
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    meet = np.all(np.minimum(hi[None, :], grown[:, 2:]) > np.maximum(lo[None, :], grown[:, :2]), axis=1)
    if not meet.any():
        return False
    xs, ys = np.arange(lo[0], hi[0] + step_m, step_m), np.arange(lo[1], hi[1] + step_m, step_m)
    grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    grid = np.concatenate([grid[inside_polygon(polygon, grid)], polygon])
    r = grown[meet]
    inside = (grid[:, None, 0] > r[None, :, 0]) & (grid[:, None, 0] < r[None, :, 2])
    inside &= (grid[:, None, 1] > r[None, :, 1]) & (grid[:, None, 1] < r[None, :, 3])
    return bool(inside.any())


# --- open areas -------------------------------------------------------------------------


def draw_open_areas(
    topomap: TopoMap,
    xy: Mapping[str, np.ndarray],
    half_of: Mapping[str, tuple[float, float]],
    probability: float,
    size_m: tuple[float, float],
    skip: set[str],
    others_of: Mapping[str, Rects],
    clearance_m: float,
    robot_radius_m: float,
    rng: np.random.Generator,
) -> list[Region]:
    """Open areas beside nodes with one or two perpendicular exits (a corner or a dead
    end), on the free quadrant; shrunk to keep clear of `others_of[node]`, left out when
    they cannot."""
    regions: list[Region] = []
    for node in topomap.nodes:
        exits = topomap.exits(node)
        draw, a, b = float(rng.random()), float(rng.uniform(*size_m)), float(rng.uniform(*size_m))
        if node in skip or draw >= probability or not 1 <= len(exits) <= 2:
            continue
        free = [h for h in Heading if h not in exits and h not in topomap.nodes[node].openings]
        ew = [h for h in free if h in (Heading.E, Heading.W)]
        ns = [h for h in free if h in (Heading.N, Heading.S)]
        if not ew or not ns:
            continue
        sx, sy = ew[0].unit[0], ns[0].unit[1]
        hx, hy = half_of[node]
        c = xy[node]
        for shrink in np.linspace(1.0, 0.4, 7):
            far_x, far_y = c[0] + sx * (hx + a * shrink), c[1] + sy * (hy + b * shrink)
            near_x, near_y = c[0] - sx * hx, c[1] - sy * hy
            rect = np.array([min(far_x, near_x), min(far_y, near_y), max(far_x, near_x), max(far_y, near_y)])
            if not _near_any(rect_polygon(rect), others_of[node], clearance_m):
                inner = rect + np.array([1, 1, -1, -1]) * (robot_radius_m + 0.3)
                entry = c + np.array([sx * hx, sy * hy]) * 0.5
                regions.append(Region("open", f"{node}:open", node, (rect_polygon(rect),), entry, inner))
                break
    return regions


def opening_region(node: str, side: Heading, rects: list[np.ndarray], robot_radius_m: float) -> Region:
    """The region of an opening from `pipeline.sim.openings.place_opening`'s rectangles:
    a door passage and the room behind it, or an alcove alone."""
    kind = "room" if len(rects) == 2 else "alcove"
    door, space = rects[0], rects[-1]
    margin = np.minimum(robot_radius_m + 0.2, (space[2:] - space[:2]) / 2)
    inner = np.concatenate([space[:2] + margin, space[2:] - margin])
    entry = (door[:2] + door[2:]) / 2
    return Region(kind, f"{node}:{side.name}", node, tuple(rect_polygon(r) for r in rects), entry, inner)


# --- walls of polygons ------------------------------------------------------------------


def polygon_walls(free: list[np.ndarray], cut: list[np.ndarray]) -> Walls:
    """The boundary of the union of `free` polygons less the `cut` ones, as segments (W, 4)."""
    from shapely import Polygon, union_all  # noqa: PLC0415 (shapely only for buildings with polygons)

    space = union_all([Polygon(p) for p in free])
    if cut:
        space = space.difference(union_all([Polygon(p) for p in cut]))
    space = space.buffer(0)
    segments: list[np.ndarray] = []
    for geom in getattr(space, "geoms", [space]):
        for ring in [geom.exterior, *geom.interiors]:
            xy = np.asarray(ring.coords)
            segments.append(np.column_stack([xy[:-1], xy[1:]]))
    walls = np.concatenate(segments) if segments else np.empty((0, 4))
    keep = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]) > 1e-9
    return walls[keep]
