"""Layout: where a map's nodes are, given its true lengths, and the checks no building fails.

A corridor's true length is the distance between the centres of its two end nodes; the
map's first node is at the origin. A node is a junction rectangle, as wide in x as its
north-south corridors and as tall in y as its east-west ones (a square where it has
corridors on one axis only). Every corridor of a straight run (a chain of corridors through
nodes that have exits on both opposite sides, like a hallway past its doors) has the same
width.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.errors import MapError, TruthError
from pipeline.model.topomap import Heading, TopoMap
from pipeline.sim.geometry import Rects, inside_any

__all__ = ["WorldParams", "layout_nodes", "straight_runs", "check_layout", "element_rects", "node_half_sizes"]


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


def node_half_sizes(topomap: TopoMap, node: str, width_of: Mapping[str, float]) -> tuple[float, float]:
    """Half extents (x, y) of a node's junction rectangle."""
    exits = topomap.exits(node)
    ns = [width_of[exits[s]] for s in (Heading.N, Heading.S) if s in exits]
    ew = [width_of[exits[s]] for s in (Heading.E, Heading.W) if s in exits]
    hx = max(ns) / 2 if ns else max(ew) / 2
    hy = max(ew) / 2 if ew else max(ns) / 2
    return hx, hy


def element_rects(
    topomap: TopoMap, xy: Mapping[str, np.ndarray], width_of: Mapping[str, float]
) -> tuple[Rects, Rects]:
    """Node rectangles (N, 4) and corridor rectangles (C, 4) for the given widths."""
    nodes = []
    for n in topomap.nodes:
        hx, hy = node_half_sizes(topomap, n, width_of)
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
    node_rects, corridor_rects = element_rects(topomap, xy, widest)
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
