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
from dataclasses import dataclass, field

import numpy as np

from pipeline.model.topomap import TopoMap
from pipeline.sim.features import (
    Bend,
    Region,
    centre_offset,
    curved_corridor,
    draw_bends,
    draw_open_areas,
    draw_sagittas,
    inside_polygon,
    opening_region,
    polygon_walls,
    rect_polygon,
)
from pipeline.sim.geometry import XY, Rects, Walls, _in_rects, union_boundary
from pipeline.sim.layout import (
    WorldParams,
    check_layout,
    element_rects,
    layout_nodes,
    node_half_sizes,
    straight_runs,
)
from pipeline.sim.openings import place_opening
from pipeline.sim.variants import BUILDINGS, BuildingVariant

__all__ = ["World", "WorldParams", "Placement", "NODE", "CORRIDOR", "REGION", "OUTSIDE", "build_world", "locate"]

NODE, CORRIDOR, REGION, OUTSIDE = 0, 1, 2, -1
"""Kinds of place returned by `locate`."""


@dataclass(frozen=True)
class World:
    """A laid-out building: element rectangles, wall segments, node centres.

    node_xy: shape (N, 2), in `node_names` order; node_rects: shape (N, 4);
    corridor_rects: shape (C, 4), in `corridor_names` order (a curved corridor's covers its
    curve); corridor_width_m: shape (C,); room_rects: doors, rooms, alcoves and open areas,
    shape (R, 4); walls: shape (W, 4); regions: the off-map places (rooms, alcoves, open
    areas, bends); sagitta_m: how far each curved corridor bows; bends: the diagonal bends
    by node.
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
    regions: tuple[Region, ...] = ()
    sagitta_m: Mapping[str, float] = field(default_factory=dict)
    bends: Mapping[str, Bend] = field(default_factory=dict)

    def xy(self, node: str) -> np.ndarray:
        """The centre of a node, shape (2,)."""
        return self.node_xy[self.node_names.index(node)]

    def centre_line(self, corridor: str, t_m: np.ndarray | float) -> np.ndarray:
        """Points on a corridor's centre line `t_m` metres from its start node's centre
        along its heading (off the straight line where it curves), shape (..., 2)."""
        c = self.topomap.corridors[corridor]
        u = np.asarray(c.heading.unit, dtype=float)
        t = np.asarray(t_m, dtype=float)
        offset = centre_offset(self.sagitta_m.get(corridor, 0.0), self.lengths_m[corridor], t)
        return self.xy(c.start) + t[..., None] * u + offset[..., None] * np.array([-u[1], u[0]])

    def openings_of(self, node: str) -> tuple[Region, ...]:
        """The rooms and alcoves behind a node's openings."""
        return tuple(r for r in self.regions if r.node == node and r.kind in ("room", "alcove"))

    @property
    def free_rects(self) -> Rects:
        """Every rectangle of free space, shape (K, 4) (a bend's passage is not one)."""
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
    params: WorldParams | None = None,
    variant: BuildingVariant | None = None,
) -> World:
    """Lay out the building: nodes from the lengths, widths per straight run, rooms behind
    openings, and the walls around it all; a variant adds curves, bends and open areas
    (`pipeline.sim.features`). `source` names the truth in errors."""
    variant = variant if variant is not None else BUILDINGS["plain"]
    params = params if params is not None else variant.params
    xy = layout_nodes(topomap, lengths_m, source)
    check_layout(topomap, xy, source, max(params.corridor_width_m[1], 2.4), params.clearance_m)
    runs = straight_runs(topomap)
    run_width = rng.uniform(*params.corridor_width_m, size=max(runs.values()) + 1)
    width_of = {c: float(run_width[runs[c]]) for c in topomap.corridors}
    extra = None if variant.plain else np.random.default_rng(int(rng.integers(2**63)))
    sagitta = {} if extra is None else draw_sagittas(topomap, lengths_m, variant.sagitta_m, variant.curve_min_length_m, extra)
    node_rects, corridor_rects = element_rects(topomap, xy, width_of)
    for k, name in enumerate(topomap.corridors):  # a curved corridor's rectangle covers its curve
        bow = abs(sagitta.get(name, 0.0))
        grow = np.array([-1, -1, 1, 1]) * bow * np.array([1, 0, 1, 0] if topomap.corridors[name].heading % 2 == 0 else [0, 1, 0, 1])
        corridor_rects[k] += grow
    half_of = {n: node_half_sizes(topomap, n, width_of) for n in topomap.nodes}
    corridor_ends = [(c.start, c.end) for c in topomap.corridors.values()]

    def others_of(node: str, extra_rects: list[np.ndarray]) -> Rects:
        apart = [k for k, ends in enumerate(corridor_ends) if node not in ends]
        mine = list(topomap.nodes).index(node)
        return np.concatenate([np.delete(node_rects, mine, axis=0), corridor_rects[apart], np.array(extra_rects).reshape(-1, 4)])

    regions: list[Region] = []
    rooms: list[np.ndarray] = []
    for name, node in topomap.nodes.items():
        for side in sorted(node.openings):
            # the node's own corridors lie on its other sides: they cannot be in the way
            rects = place_opening(name, side, xy[name], half_of[name], others_of(name, rooms), params, rng, source)
            rooms += rects
            regions.append(opening_region(name, side, rects, 0.25))
    bends: dict[str, Bend] = {}
    cutoffs: list[np.ndarray] = []
    reserved: list[np.ndarray] = list(rooms)  # what bends and open areas keep clear of
    if extra is not None and variant.bend_probability > 0:
        others = {n: others_of(n, reserved) for n in topomap.nodes}
        bends, passages, cutoffs = draw_bends(
            topomap, xy, half_of, lengths_m, width_of, variant.bend_probability, variant.bend_cut_m, others, params.clearance_m, extra
        )
        regions += passages
        reserved += [np.concatenate([r.polygons[0].min(axis=0), r.polygons[0].max(axis=0)]) for r in passages]
    if extra is not None and variant.open_probability > 0:
        others = {n: others_of(n, reserved) for n in topomap.nodes}
        regions += draw_open_areas(
            topomap, xy, half_of, variant.open_probability, variant.open_size_m, set(bends), others, params.clearance_m, 0.25, extra
        )
    open_rects = [np.concatenate([r.polygons[0].min(axis=0), r.polygons[0].max(axis=0)]) for r in regions if r.kind == "open"]
    room_rects = np.array(rooms + open_rects, dtype=float).reshape(-1, 4)
    if sagitta or cutoffs:
        corridors = [
            curved_corridor(xy[c.start], xy[c.end], width_of[name], sagitta[name])
            if name in sagitta
            else rect_polygon(_straight_rect(xy[c.start], xy[c.end], width_of[name]))
            for name, c in topomap.corridors.items()
        ]
        free = [rect_polygon(r) for r in np.concatenate([node_rects, room_rects])] + corridors
        free += [r.polygons[0] for r in regions if r.kind == "bend"]
        walls = polygon_walls(free, cutoffs)
    else:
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
        regions=tuple(regions),
        sagitta_m=sagitta,
        bends=bends,
    )


def _straight_rect(a: np.ndarray, b: np.ndarray, width_m: float) -> np.ndarray:
    half = width_m / 2
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    if a[0] == b[0]:
        return np.array([lo[0] - half, lo[1], hi[0] + half, hi[1]])
    return np.array([lo[0], lo[1] - half, hi[0], hi[1] + half])


@dataclass(frozen=True)
class Placement:
    """Where points are in the building. Shapes (N,).

    kind: NODE, CORRIDOR, REGION (off the map: in a room, alcove, open area or bend) or
    OUTSIDE (not in free space); index: into `World.node_names`, `World.corridor_names`
    or `World.regions` (-1 outside); position_m: along the corridor from its `from`
    node's centre (NaN elsewhere).
    """

    kind: np.ndarray
    index: np.ndarray
    position_m: np.ndarray


def locate(world: World, points: XY) -> Placement:
    """The node (inside its junction rectangle; the nearest centre where two overlap),
    corridor or off-map region each point is in, and the position along the corridor."""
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
    for r, region in enumerate(world.regions):
        # a bend's passage takes precedence over the node and corridor ends it cuts across
        todo = (kind == OUTSIDE) | (region.kind == "bend")
        if not todo.any():
            continue
        inside = np.zeros(n, dtype=bool)
        for polygon in region.polygons:
            inside[todo] |= inside_polygon(polygon, p[todo])
        kind[inside], index[inside], position[inside] = REGION, r, math.nan
    return Placement(kind=kind, index=index, position_m=position)
