"""The building in continuous space, laid out from a topological map and its true lengths.

Conventions (`pipeline.sim.frames`): the building frame has x east and y north, in metres,
with the map's first node at the origin. Free space is the union of axis-aligned
rectangles (`pipeline.sim.geometry`):

- a corridor: the strip between its end-node centres, as wide as the corridor;
- a node: a junction rectangle (`pipeline.sim.layout`);
- an opening of a node (a door or alcove, `pipeline.sim.openings`).

Walls are the boundary of the union, as line segments, so a sensor sees into junctions,
corridors and rooms alike (`pipeline.sim.rays`). `locate` says where a point is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.model.topomap import TopoMap
from pipeline.sim.geometry import XY, Rects, Walls, _in_rects, union_boundary
from pipeline.sim.layout import WorldParams, check_layout, element_rects, layout_nodes, node_half_sizes, straight_runs
from pipeline.sim.openings import place_opening

__all__ = ["World", "WorldParams", "Placement", "NODE", "CORRIDOR", "OUTSIDE", "build_world", "locate"]

NODE, CORRIDOR, OUTSIDE = 0, 1, -1
"""Kinds of place returned by `locate`."""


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
    node_rects, corridor_rects = element_rects(topomap, xy, width_of)
    corridor_ends = [(c.start, c.end) for c in topomap.corridors.values()]
    rooms: list[np.ndarray] = []
    for i, (name, node) in enumerate(topomap.nodes.items()):
        half = node_half_sizes(topomap, name, width_of)
        for side in sorted(node.openings):
            # the node's own corridors lie on its other sides: they cannot be in the way
            apart = [k for k, ends in enumerate(corridor_ends) if name not in ends]
            taken = np.concatenate([np.delete(node_rects, i, axis=0), corridor_rects[apart], np.array(rooms).reshape(-1, 4)])
            rooms += place_opening(name, side, xy[name], half, taken, params, rng, source)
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
