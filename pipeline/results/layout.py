"""Where a learned map's nodes go and what colour says how sure a length is: shared by
the pictures (`plots`) and the exports (`export`), without matplotlib, so that a stage
that only exports does not load it."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pipeline.model.topomap import TopoMap

__all__ = ["CERTAINTY_COLOURS", "certainty_colour", "learned_layout"]


def learned_layout(topomap: TopoMap, lengths_m: Mapping[str, float]) -> dict[str, tuple[float, float]]:
    """Node positions that best fit the corridors' lengths and headings (least squares).

    Every corridor says `to - from = length x heading`; on a loop these cannot all hold
    when the lengths are off, so the misfit is shared out. The first node of each
    connected part sits at the origin of that part's own offset.
    """
    names = list(topomap.nodes)
    index = {n: i for i, n in enumerate(names)}
    rows, rhs_x, rhs_y = [], [], []
    for name, c in topomap.corridors.items():
        row = np.zeros(len(names))
        row[index[c.end]], row[index[c.start]] = 1.0, -1.0
        dx, dy = c.heading.unit
        rows.append(row)
        rhs_x.append(lengths_m[name] * dx)
        rhs_y.append(lengths_m[name] * dy)
    anchor = np.zeros(len(names))
    anchor[0] = 1.0
    a = np.vstack([*rows, anchor])
    x = np.linalg.lstsq(a, np.array([*rhs_x, 0.0]), rcond=None)[0]
    y = np.linalg.lstsq(a, np.array([*rhs_y, 0.0]), rcond=None)[0]
    return {n: (float(x[i]), float(y[i])) for n, i in index.items()}


CERTAINTY_COLOURS = ("#c62828", "#e65100", "#827717", "#2e7d32")
"""Probability of the learned length, evenly spaced from 0 to 1: red (unsure) through
orange and olive to green (sure), every shade dark enough to see on white (no pale
yellow in the middle)."""

_RAMP = np.array([[int(h[k : k + 2], 16) / 255.0 for k in (1, 3, 5)] for h in CERTAINTY_COLOURS])


def certainty_colour(probability: float) -> tuple[float, float, float, float]:
    """The colour of a learned length's probability (RGBA, 0-1): the ramp through
    `CERTAINTY_COLOURS`, linear between them."""
    where = np.linspace(0.0, 1.0, len(_RAMP))
    p = float(np.clip(probability, 0.0, 1.0))
    r, g, b = (float(np.interp(p, where, _RAMP[:, k])) for k in range(3))
    return r, g, b, 1.0
