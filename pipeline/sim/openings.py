"""Openings of a node: a door passage through a wall with a small room behind, or an alcove.

An opening is a gap about 1 m wide centred on that side of the node's junction rectangle;
what lies behind is drawn, then shrunk until it keeps clear of the rest of the building.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import TruthError
from pipeline.model.topomap import Heading
from pipeline.sim.geometry import Rects
from pipeline.sim.layout import WorldParams

__all__ = ["place_opening"]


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


def place_opening(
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
