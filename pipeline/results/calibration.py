"""Is a reported probability a promise kept? Reliability bins and the Brier score.

Each learned corridor reports the probability of its most probable length. Over many
corridors with known truth, those reported near p should be exactly right about a share p
of the time. `calibration` bins the reports by probability and counts how often each bin
was right; the Brier score, the mean of (p - right)^2, sums calibration and sharpness in
one number (0 is perfect; always saying 0.5 scores 0.25).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["CalibrationBin", "Calibration", "calibration", "DEFAULT_EDGES"]

DEFAULT_EDGES = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0)
"""Bin edges; the last bin, [0.9, 1], is the one the honesty target speaks of."""


@dataclass(frozen=True)
class CalibrationBin:
    """Reports with probability in [lo, hi) (the last bin includes 1)."""

    lo: float
    hi: float
    count: int
    right: int
    mean_probability: float

    @property
    def right_share(self) -> float:
        return self.right / self.count if self.count else float("nan")


@dataclass(frozen=True)
class Calibration:
    bins: tuple[CalibrationBin, ...]
    brier: float
    n: int

    def format(self) -> str:
        """A reliability table: per bin, how many, mean reported p, how often right."""
        lines = ["reported p   | corridors | mean p | exactly right"]
        for b in self.bins:
            share = f"{100 * b.right_share:5.1f} %" if b.count else "    -"
            mean = f"{b.mean_probability:6.2f}" if b.count else "     -"
            lines.append(f"[{b.lo:.2f}, {b.hi:.2f}{']' if b.hi >= 1.0 else ')'} | {b.count:9d} | {mean} | {share}")
        lines.append(f"Brier score {self.brier:.4f} over {self.n} corridors")
        return "\n".join(lines)


def calibration(
    probabilities: Sequence[float], right: Sequence[bool], edges: Sequence[float] = DEFAULT_EDGES
) -> Calibration:
    """Reliability of reported probabilities against whether each report was right."""
    p = np.asarray(probabilities, dtype=float)
    r = np.asarray(right, dtype=bool)
    if p.shape != r.shape:
        msg = f"{p.size} probabilities but {r.size} outcomes"
        raise ValueError(msg)
    index = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, len(edges) - 2)
    bins = []
    for i in range(len(edges) - 1):
        inside = index == i
        count = int(inside.sum())
        bins.append(
            CalibrationBin(
                float(edges[i]), float(edges[i + 1]), count, int(r[inside].sum()),
                float(p[inside].mean()) if count else float("nan"),
            )
        )
    brier = float(np.mean((p - r) ** 2)) if p.size else float("nan")
    return Calibration(tuple(bins), brier, int(p.size))
