"""Ray casting against wall segments, many rays at once (for the range sensors)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.sim.geometry import XY, Walls

__all__ = ["RayHits", "walls_near", "cast_rays"]

_EPS = 1e-9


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
