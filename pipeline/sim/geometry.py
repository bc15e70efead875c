"""Free space as a union of axis-aligned rectangles, and its walls.

Arrays: `Rects` shape (K, 4) as (xmin, ymin, xmax, ymax); `Walls` shape (W, 4) as
(x0, y0, x1, y1); points `XY` shape (N, 2).
"""

from __future__ import annotations

from typing import Any, TypeAlias

import numpy as np

__all__ = ["Rects", "Walls", "XY", "inside_any", "union_boundary"]

Rects: TypeAlias = np.ndarray
Walls: TypeAlias = np.ndarray
XY: TypeAlias = np.ndarray

_EPS = 1e-9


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
