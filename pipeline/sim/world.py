"""The building in continuous space, laid out from a topological map and its true lengths.

Conventions: the building frame has x east and y north, in metres, with the map's first
node at the origin; a yaw is counter-clockwise from +x (the ROS convention), so heading E is
yaw 0 and N is yaw pi/2. A corridor's true length is the distance between the centres of
its two end nodes. Free space is the union of axis-aligned rectangles:

- a corridor: the strip between its end-node centres, as wide as the corridor;
- a node: a junction rectangle, as wide in x as its north-south corridors and as tall in y
  as its east-west ones (a square where it has corridors on one axis only);
- an opening of a node (a door or alcove): a gap about 1 m wide centred on that side,
  either an alcove behind it or a door passage through a wall with a small room behind.

Every corridor of a straight run (a chain of corridors through nodes that have exits on
both opposite sides, like a hallway past its doors) has the same width, drawn once per run.
Walls are the boundary of the union, as line segments, so a sensor sees into junctions,
corridors and rooms alike. `cast_rays` intersects many rays with the walls at once.

Arrays: `Rects` shape (K, 4) as (xmin, ymin, xmax, ymax); `Walls` shape (W, 4) as
(x0, y0, x1, y1); points `XY` shape (N, 2).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np

from pipeline.errors import MapError, TruthError
from pipeline.model.topomap import Heading, TopoMap

__all__ = [
    "Rects",
    "Walls",
    "XY",
    "WorldParams",
    "World",
    "RayHits",
    "Placement",
    "NODE",
    "CORRIDOR",
    "OUTSIDE",
    "yaw_of_heading",
    "compass_of_yaw",
    "layout_nodes",
    "straight_runs",
    "check_layout",
    "build_world",
    "union_boundary",
    "inside_any",
    "walls_near",
    "cast_rays",
    "locate",
]

Rects: TypeAlias = np.ndarray
Walls: TypeAlias = np.ndarray
XY: TypeAlias = np.ndarray

NODE, CORRIDOR, OUTSIDE = 0, 1, -1
"""Kinds of place returned by `locate`."""

_EPS = 1e-9


@dataclass(frozen=True)
class WorldParams:
    """Ranges the building's geometry is drawn from (metres)."""

    corridor_width_m: tuple[float, float] = (1.8, 2.4)
    door_width_m: tuple[float, float] = (0.9, 1.1)
    wall_thickness_m: float = 0.15
    room_depth_m: tuple[float, float] = (2.0, 3.0)
    room_width_m: tuple[float, float] = (2.0, 3.5)
    alcove_depth_m: tuple[float, float] = (0.6, 1.2)
    alcove_probability: float = 0.3
    clearance_m: float = 0.1


@dataclass(frozen=True)
class World:
    """A laid-out building: element rectangles, wall segments, node centres.

    node_xy: shape (N, 2), in `node_names` order; node_rects: shape (N, 4);
    corridor_rects: shape (C, 4), in `corridor_names` order; corridor_width_m: shape (C,);
    room_rects: doors, rooms and alcoves, shape (R, 4); walls: shape (W, 4).
    """

    topomap: TopoMap
    lengths_m: Mapping[str, int]
    node_names: tuple[str, ...]
    corridor_names: tuple[str, ...]
    node_xy: np.ndarray
    node_rects: Rects
    corridor_rects: Rects
    corridor_width_m: np.ndarray
    room_rects: Rects
    walls: Walls

    def xy(self, node: str) -> np.ndarray:
        """The centre of a node, shape (2,)."""
        return self.node_xy[self.node_names.index(node)]

    @property
    def free_rects(self) -> Rects:
        """Every rectangle of free space, shape (K, 4)."""
        return np.concatenate([self.node_rects, self.corridor_rects, self.room_rects])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the walls."""
        w = self.walls
        return (
            float(min(w[:, 0].min(), w[:, 2].min())),
            float(min(w[:, 1].min(), w[:, 3].min())),
            float(max(w[:, 0].max(), w[:, 2].max())),
            float(max(w[:, 1].max(), w[:, 3].max())),
        )


def yaw_of_heading(heading: Heading) -> float:
    """The yaw (rad, counter-clockwise from east) of a compass heading."""
    dx, dy = heading.unit
    return math.atan2(dy, dx)


def compass_of_yaw(yaw_rad: np.ndarray) -> np.ndarray:
    """The nearest compass heading (`Heading` values, N=0 clockwise) of yaws, same shape."""
    return np.mod(np.rint((math.pi / 2 - np.asarray(yaw_rad)) / (math.pi / 2)), 4).astype(np.int8)


# --- layout: where the nodes are -------------------------------------------------------


def layout_nodes(topomap: TopoMap, lengths_m: Mapping[str, int], source: str) -> dict[str, np.ndarray]:
    """Node centres (shape (2,) each), walking corridors from the map's first node.

    Raises `TruthError` naming `source` and the first corridor (breadth first, map order)
    whose far end is already placed elsewhere, and `MapError` for a map in pieces.
    """
    missing = [c for c in topomap.corridors if c not in lengths_m]
    if missing:
        raise TruthError(f"{source}: no length for corridor {missing[0]!r} of map {topomap.source}")
    first = next(iter(topomap.nodes))
    placed = {first: np.zeros(2)}
    queue = deque([first])
    closed: set[str] = set()
    while queue:
        node = queue.popleft()
        for name, c in topomap.corridors.items():
            if name in closed or node not in (c.start, c.end):
                continue
            closed.add(name)
            other = topomap.other_end(name, node)
            step = np.asarray(c.heading.unit, dtype=float) * lengths_m[name]
            expected = placed[node] + (step if node == c.start else -step)
            if other not in placed:
                placed[other] = expected
                queue.append(other)
                continue
            gap = float(np.hypot(*(expected - placed[other])))
            if gap > 1e-6:
                raise TruthError(
                    f"{source}: corridor {name} does not close the loop: its ends are "
                    f"{gap:.1f} m apart from where the lengths put them"
                )
    unreached = [n for n in topomap.nodes if n not in placed]
    if unreached:
        raise MapError(f"{topomap.source}: nodes: {unreached[0]} is not connected to {first}")
    return {n: placed[n] for n in topomap.nodes}


def straight_runs(topomap: TopoMap) -> dict[str, int]:
    """Run index of every corridor: corridors joined through a node that has exits on two
    opposite sides (and so continue straight through it) share a run."""
    parent = {c: c for c in topomap.corridors}

    def root(c: str) -> str:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    for node in topomap.nodes:
        exits = topomap.exits(node)
        for side in (Heading.N, Heading.E):
            if side in exits and side.opposite in exits:
                parent[root(exits[side])] = root(exits[side.opposite])
    roots: dict[str, int] = {}
    return {c: roots.setdefault(root(c), len(roots)) for c in topomap.corridors}


def _corridor_rect(a: np.ndarray, b: np.ndarray, width_m: float) -> np.ndarray:
    """The strip from centre `a` to centre `b`, shape (4,)."""
    half = width_m / 2
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    if a[0] == b[0]:
        return np.array([lo[0] - half, lo[1], hi[0] + half, hi[1]])
    return np.array([lo[0], lo[1] - half, hi[0], hi[1] + half])


def _node_half_sizes(topomap: TopoMap, node: str, width_of: Mapping[str, float]) -> tuple[float, float]:
    """Half extents (x, y) of a node's junction rectangle."""
    exits = topomap.exits(node)
    ns = [width_of[exits[s]] for s in (Heading.N, Heading.S) if s in exits]
    ew = [width_of[exits[s]] for s in (Heading.E, Heading.W) if s in exits]
    hx = max(ns) / 2 if ns else max(ew) / 2
    hy = max(ew) / 2 if ew else max(ns) / 2
    return hx, hy


def _element_rects(
    topomap: TopoMap, xy: Mapping[str, np.ndarray], width_of: Mapping[str, float]
) -> tuple[Rects, Rects]:
    """Node rectangles (N, 4) and corridor rectangles (C, 4) for the given widths."""
    nodes = []
    for n in topomap.nodes:
        hx, hy = _node_half_sizes(topomap, n, width_of)
        nodes.append([xy[n][0] - hx, xy[n][1] - hy, xy[n][0] + hx, xy[n][1] + hy])
    corridors = [
        _corridor_rect(xy[c.start], xy[c.end], width_of[name]) for name, c in topomap.corridors.items()
    ]
    return np.array(nodes, dtype=float).reshape(-1, 4), np.array(corridors, dtype=float).reshape(-1, 4)


def _on_segment_interior(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether point `p` lies strictly between `a` and `b` on the axis-aligned segment."""
    if a[0] == b[0]:
        return abs(p[0] - a[0]) < 1e-6 and min(a[1], b[1]) + 1e-6 < p[1] < max(a[1], b[1]) - 1e-6
    return abs(p[1] - a[1]) < 1e-6 and min(a[0], b[0]) + 1e-6 < p[0] < max(a[0], b[0]) - 1e-6


def check_layout(
    topomap: TopoMap,
    xy: Mapping[str, np.ndarray],
    source: str,
    max_width_m: float = 2.4,
    clearance_m: float = 0.1,
) -> None:
    """Reject geometry no building can have: two nodes on one spot, a node inside a
    corridor, corridors that cross without a junction, or elements so close (at the widest
    corridors) that no wall fits between them where nothing else is free space."""
    names = list(topomap.nodes)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if np.allclose(xy[a], xy[b], atol=1e-6):
                x, y = xy[a]
                raise TruthError(f"{source}: nodes {a} and {b} land on the same spot ({x:g}, {y:g}) m")
    for cname, c in topomap.corridors.items():
        for n in names:
            if _on_segment_interior(xy[n], xy[c.start], xy[c.end]):
                raise TruthError(f"{source}: node {n} lies inside corridor {cname}")
    corridors = list(topomap.corridors.items())
    for i, (an, a) in enumerate(corridors):
        for bn, b in corridors[i + 1 :]:
            if (a.heading % 2) == (b.heading % 2):
                continue
            h, v = (a, b) if a.heading in (Heading.E, Heading.W) else (b, a)
            cross = np.array([xy[v.start][0], xy[h.start][1]])
            if _on_segment_interior(cross, xy[h.start], xy[h.end]) and _on_segment_interior(
                cross, xy[v.start], xy[v.end]
            ):
                raise TruthError(f"{source}: corridors {an} and {bn} cross without a junction")
    _check_clearance(topomap, xy, source, max_width_m, clearance_m)


def _check_clearance(
    topomap: TopoMap, xy: Mapping[str, np.ndarray], source: str, width_m: float, clearance_m: float
) -> None:
    widest = {c: width_m for c in topomap.corridors}
    node_rects, corridor_rects = _element_rects(topomap, xy, widest)
    rects = np.concatenate([node_rects, corridor_rects])
    labels = [f"node {n}" for n in topomap.nodes] + [f"corridor {c}" for c in topomap.corridors]
    ends = [{n} for n in topomap.nodes] + [{c.start, c.end} for c in topomap.corridors.values()]
    joined = [{c.start, c.end} for c in topomap.corridors.values()]
    n_nodes = len(node_rects)
    grown = rects + np.array([-1, -1, 1, 1]) * clearance_m / 2
    lo_all = np.maximum(grown[:, None, :2], grown[None, :, :2])
    hi_all = np.minimum(grown[:, None, 2:], grown[None, :, 2:])
    meet = np.triu(np.all(hi_all > lo_all, axis=-1), k=1)
    for i, j in zip(*np.nonzero(meet)):
        if ends[i] & ends[j]:
            continue  # a corridor and its end node, or corridors meeting at a node
        if j < n_nodes and ends[i] | ends[j] in joined:
            continue  # two nodes joined by a corridor
        lo, hi = lo_all[i, j], hi_all[i, j]
        grid = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 7), np.linspace(lo[1], hi[1], 7)), -1)
        others = np.delete(rects, [i, j], axis=0)
        if not inside_any(others, grid.reshape(-1, 2)).all():  # they would touch where nothing else is free
            raise TruthError(
                f"{source}: {labels[i]} and {labels[j]} are too close: no wall fits between "
                f"them with corridors up to {width_m:g} m wide"
            )


# --- free space and walls ---------------------------------------------------------------


def _in_rects(points: XY, rects: Rects) -> np.ndarray:
    """Whether each point lies in (or on the border of) each rectangle, shape (N, K)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    x, y, r = p[:, 0:1], p[:, 1:2], np.asarray(rects, dtype=float).reshape(1, -1, 4)
    return (x >= r[..., 0] - _EPS) & (x <= r[..., 2] + _EPS) & (y >= r[..., 1] - _EPS) & (y <= r[..., 3] + _EPS)


def inside_any(rects: Rects, points: XY) -> np.ndarray:
    """Whether each point lies in (or on the border of) any rectangle, shape (N,)."""
    return _in_rects(points, rects).any(axis=1)


def union_boundary(rects: Rects, probe_m: float = 1e-6) -> Walls:
    """The boundary of a union of axis-aligned rectangles as merged wall segments (W, 4).

    Each rectangle edge is cut where other rectangles' edges cross its line; a piece is a
    wall when the point just outside its middle is free of every rectangle.
    """
    rects = np.asarray(rects, dtype=float)
    pieces: list[tuple[int, float, int, float, float]] = []  # axis, line, side, lo, hi
    for xmin, ymin, xmax, ymax in rects:
        for axis, line, side, lo, hi in (
            (0, ymin, -1, xmin, xmax),  # axis 0: horizontal edge at y = line, x in [lo, hi]
            (0, ymax, +1, xmin, xmax),
            (1, xmin, -1, ymin, ymax),  # axis 1: vertical edge at x = line, y in [lo, hi]
            (1, xmax, +1, ymin, ymax),
        ):
            along = rects[:, [0, 2]] if axis == 0 else rects[:, [1, 3]]
            cuts = np.unique(np.concatenate([[lo, hi], along[(along > lo) & (along < hi)]]))
            mids = (cuts[:-1] + cuts[1:]) / 2
            probe = np.full(len(mids), line + side * probe_m)
            points = np.column_stack([mids, probe] if axis == 0 else [probe, mids])
            free = ~inside_any(rects, points)
            pieces += [(axis, line, side, a, b) for a, b, f in zip(cuts[:-1], cuts[1:], free) if f]
    return _merge_pieces(pieces)


def _merge_pieces(pieces: list[tuple[int, float, int, float, float]]) -> Walls:
    """Merge collinear touching pieces facing the same way into single segments."""
    pieces = sorted((a, round(line, 9), s, lo, hi) for a, line, s, lo, hi in pieces)
    walls: list[list[float]] = []
    current: list[Any] = []
    for axis, line, side, lo, hi in pieces:
        if current and current[:3] == [axis, line, side] and lo <= current[4] + 1e-9:
            current[4] = max(current[4], hi)
            continue
        if current:
            walls.append(_segment(*current))
        current = [axis, line, side, lo, hi]
    if current:
        walls.append(_segment(*current))
    return np.array(walls, dtype=float).reshape(-1, 4)


def _segment(axis: int, line: float, side: int, lo: float, hi: float) -> list[float]:
    return [lo, line, hi, line] if axis == 0 else [line, lo, line, hi]


# --- openings: doors, rooms and alcoves -------------------------------------------------


def _opening_rects(
    side: Heading,
    centre: np.ndarray,
    half: tuple[float, float],
    door_m: float,
    depth_m: float,
    width_m: float,
    wall_m: float,
) -> list[np.ndarray]:
    """The door passage (if `wall_m` > 0) and the room or alcove behind it, beyond the
    node rectangle's `side` edge; each shape (4,)."""
    ux, uy = side.unit
    edge = (half[0] if ux else half[1])
    rects = []
    for near, far, w in ((edge, edge + wall_m, door_m), (edge + wall_m, edge + wall_m + depth_m, width_m)):
        if far <= near:
            continue
        if ux:  # east or west: the opening spans y
            xs = sorted((centre[0] + ux * near, centre[0] + ux * far))
            rects.append(np.array([xs[0], centre[1] - w / 2, xs[1], centre[1] + w / 2]))
        else:
            ys = sorted((centre[1] + uy * near, centre[1] + uy * far))
            rects.append(np.array([centre[0] - w / 2, ys[0], centre[0] + w / 2, ys[1]]))
    return rects


def _fits(rect: np.ndarray, others: Rects, clearance_m: float) -> bool:
    if len(others) == 0:
        return True
    grown = rect + np.array([-1, -1, 1, 1]) * clearance_m
    lo = np.maximum(grown[None, :2], others[:, :2])
    hi = np.minimum(grown[None, 2:], others[:, 2:])
    return not np.any(np.all(hi > lo, axis=1))


def _place_opening(
    node: str,
    side: Heading,
    centre: np.ndarray,
    half: tuple[float, float],
    taken: Rects,
    params: WorldParams,
    rng: np.random.Generator,
    source: str,
) -> list[np.ndarray]:
    """Draw a room or alcove behind an opening, shrunk until it keeps clear of `taken`."""
    door = float(rng.uniform(*params.door_width_m))
    alcove = bool(rng.random() < params.alcove_probability)
    if alcove:
        depth, width, wall = float(rng.uniform(*params.alcove_depth_m)), door, 0.0
    else:
        depth = float(rng.uniform(*params.room_depth_m))
        width = float(rng.uniform(*params.room_width_m))
        wall = params.wall_thickness_m
    for d in np.linspace(depth, min(depth, 0.5), 6):
        for w in np.linspace(width, door, 6):
            rects = _opening_rects(side, centre, half, door, float(d), float(w), wall)
            if all(_fits(r, taken, params.clearance_m) for r in rects):
                return rects
    raise TruthError(f"{source}: node {node}: no room for the opening on side {side.name}")


# --- the world --------------------------------------------------------------------------


def build_world(
    topomap: TopoMap,
    lengths_m: Mapping[str, int],
    rng: np.random.Generator,
    source: str = "<truth>",
    params: WorldParams = WorldParams(),
) -> World:
    """Lay out the building: nodes from the lengths, widths per straight run, rooms behind
    openings, and the walls around it all. `source` names the truth in errors."""
    xy = layout_nodes(topomap, lengths_m, source)
    check_layout(topomap, xy, source, params.corridor_width_m[1], params.clearance_m)
    runs = straight_runs(topomap)
    run_width = rng.uniform(*params.corridor_width_m, size=max(runs.values()) + 1)
    width_of = {c: float(run_width[runs[c]]) for c in topomap.corridors}
    node_rects, corridor_rects = _element_rects(topomap, xy, width_of)
    corridor_ends = [(c.start, c.end) for c in topomap.corridors.values()]
    rooms: list[np.ndarray] = []
    for i, (name, node) in enumerate(topomap.nodes.items()):
        half = _node_half_sizes(topomap, name, width_of)
        for side in sorted(node.openings):
            # the node's own corridors lie on its other sides: they cannot be in the way
            apart = [k for k, ends in enumerate(corridor_ends) if name not in ends]
            taken = np.concatenate([np.delete(node_rects, i, axis=0), corridor_rects[apart], np.array(rooms).reshape(-1, 4)])
            rooms += _place_opening(name, side, xy[name], half, taken, params, rng, source)
    room_rects = np.array(rooms, dtype=float).reshape(-1, 4)
    walls = union_boundary(np.concatenate([node_rects, corridor_rects, room_rects]))
    return World(
        topomap=topomap,
        lengths_m=dict(lengths_m),
        node_names=tuple(topomap.nodes),
        corridor_names=tuple(topomap.corridors),
        node_xy=np.array([xy[n] for n in topomap.nodes]),
        node_rects=node_rects,
        corridor_rects=corridor_rects,
        corridor_width_m=np.array([width_of[c] for c in topomap.corridors]),
        room_rects=room_rects,
        walls=walls,
    )


# --- ray casting ------------------------------------------------------------------------


@dataclass(frozen=True)
class RayHits:
    """Where rays first meet a wall. Shapes (R,).

    range_m: distance to the hit (inf where none within the range); wall: index of the wall
    hit (-1 where none); cos_incidence: |cos| of the angle between ray and wall normal.
    """

    range_m: np.ndarray
    wall: np.ndarray
    cos_incidence: np.ndarray


def walls_near(walls: Walls, box: tuple[float, float, float, float], margin_m: float) -> Walls:
    """The walls whose bounding boxes meet `box` (xmin, ymin, xmax, ymax) grown by a margin."""
    xmin, ymin, xmax, ymax = box
    lo_x, hi_x = np.minimum(walls[:, 0], walls[:, 2]), np.maximum(walls[:, 0], walls[:, 2])
    lo_y, hi_y = np.minimum(walls[:, 1], walls[:, 3]), np.maximum(walls[:, 1], walls[:, 3])
    keep = (hi_x >= xmin - margin_m) & (lo_x <= xmax + margin_m) & (hi_y >= ymin - margin_m) & (lo_y <= ymax + margin_m)
    return walls[keep]


def cast_rays(
    walls: Walls,
    origins: XY,
    directions: XY,
    max_range_m: float = math.inf,
    block_elements: int = 1 << 20,
) -> RayHits:
    """First wall hit along each ray `origins + t * directions` (directions unit, (R, 2)).

    Vectorised over rays and walls in blocks of about `block_elements` ray-wall pairs.
    """
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    directions = np.asarray(directions, dtype=float).reshape(-1, 2)
    n = len(origins)
    best = np.full(n, math.inf)
    index = np.full(n, -1, dtype=np.int64)
    if len(walls) and n:
        px, py = walls[:, 0], walls[:, 1]
        ex, ey = walls[:, 2] - px, walls[:, 3] - py
        step = max(1, block_elements // len(walls))
        for lo in range(0, n, step):
            hi = min(n, lo + step)
            ox, oy = origins[lo:hi, 0:1], origins[lo:hi, 1:2]
            dx, dy = directions[lo:hi, 0:1], directions[lo:hi, 1:2]
            wx, wy = px - ox, py - oy
            denom = dx * ey - dy * ex
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (wx * ey - wy * ex) / denom
                u = (wx * dy - wy * dx) / denom
            hit = (t > _EPS) & (u >= -_EPS) & (u <= 1 + _EPS) & (denom != 0)
            t = np.where(hit, t, math.inf)
            k = np.argmin(t, axis=1)
            d = t[np.arange(hi - lo), k]
            best[lo:hi] = d
            index[lo:hi] = np.where(np.isfinite(d), k, -1)
    best[best > max_range_m] = math.inf
    index[~np.isfinite(best)] = -1
    cos_inc = np.zeros(n)
    got = index >= 0
    if got.any():
        seg = walls[index[got]]
        e = seg[:, 2:] - seg[:, :2]
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        d = directions[got]
        cos_inc[got] = np.sqrt(np.clip(1.0 - (d[:, 0] * e[:, 0] + d[:, 1] * e[:, 1]) ** 2, 0.0, 1.0))
    return RayHits(range_m=best, wall=index, cos_incidence=cos_inc)


# --- where is a pose? -------------------------------------------------------------------


@dataclass(frozen=True)
class Placement:
    """Where points are in the building. Shapes (N,).

    kind: NODE, CORRIDOR or OUTSIDE (in a room, or not in free space); index: into
    `World.node_names` or `World.corridor_names` (-1 outside); position_m: along the
    corridor from its `from` node's centre (NaN at a node or outside).
    """

    kind: np.ndarray
    index: np.ndarray
    position_m: np.ndarray


def locate(world: World, points: XY) -> Placement:
    """The node (inside its junction rectangle; the nearest centre where two overlap) or
    corridor each point is in, and the position along the corridor."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(p)
    kind = np.full(n, OUTSIDE, dtype=np.int8)
    index = np.full(n, -1, dtype=np.int64)
    position = np.full(n, math.nan)

    in_node = _in_rects(p, world.node_rects)
    centre_m = np.hypot(p[:, 0:1] - world.node_xy[None, :, 0], p[:, 1:2] - world.node_xy[None, :, 1])
    dist = np.where(in_node, centre_m, math.inf)
    at_node = in_node.any(axis=1)
    kind[at_node] = NODE
    index[at_node] = np.argmin(dist[at_node], axis=1)

    in_corr = _in_rects(p, world.corridor_rects) & ~at_node[:, None]
    at_corr = in_corr.any(axis=1)
    ci = np.argmax(in_corr, axis=1)[at_corr]
    kind[at_corr] = CORRIDOR
    index[at_corr] = ci
    starts = np.array([world.xy(world.topomap.corridors[name].start) for name in world.corridor_names])
    units = np.array([world.topomap.corridors[name].heading.unit for name in world.corridor_names], dtype=float)
    if at_corr.any():
        position[at_corr] = np.sum((p[at_corr] - starts[ci]) * units[ci], axis=1)
    return Placement(kind=kind, index=index, position_m=position)
