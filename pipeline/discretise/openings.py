"""Runs of open bins beside the way, and an opening's size class by its extent."""

from __future__ import annotations

import numpy as np

from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Report

__all__ = ['openings', 'size_of']


def openings(open_c: np.ndarray, closed_c: np.ndarray, bin_m: float, min_m: float) -> list[tuple[float, float]]:
    """(start, stop) bin positions of runs of open bins, gaps of unobserved bins allowed."""
    is_open = open_c > closed_c
    is_closed = (closed_c >= open_c) & (closed_c > 0)
    runs: list[tuple[int, int]] = []
    start: int | None = None
    last_open = 0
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


def size_of(extent_m: float, settings: DiscretiseSettings) -> int:
    if extent_m <= settings.size.small_max_m:
        return Report.SMALL
    if extent_m <= settings.size.medium_max_m:
        return Report.MEDIUM
    return Report.LARGE
