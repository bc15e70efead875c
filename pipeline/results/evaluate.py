"""Mistakes of a learned distance model against the truth, counted as in the paper's Table 1.

A corridor is a mistake when its most probable learned length is off its true length by
more than `tolerance_m` (0: any difference); a group counts once however many of its
corridors err.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping
from dataclasses import dataclass

import pyarrow as pa

from pipeline.errors import TruthError
from pipeline.tables import make_table

__all__ = ["CorridorScore", "Evaluation", "evaluate_corridors"]


@dataclass(frozen=True)
class CorridorScore:
    corridor: str
    grp: str
    learned_m: int
    true_m: int
    probability: float
    length_m: float | None = None
    """The length finer than a metre and its 90 % interval, where the table has them."""
    lo_m: float | None = None
    hi_m: float | None = None

    @property
    def error_m(self) -> int:
        return self.learned_m - self.true_m

    @property
    def fine_error_m(self) -> float | None:
        return None if self.length_m is None else self.length_m - self.true_m

    @property
    def covered(self) -> bool | None:
        """Whether the 90 % interval holds the true length."""
        if self.lo_m is None or self.hi_m is None:
            return None
        return self.lo_m <= self.true_m <= self.hi_m


@dataclass(frozen=True)
class Evaluation:
    scores: tuple[CorridorScore, ...]
    tolerance_m: int

    def is_mistake(self, score: CorridorScore) -> bool:
        return abs(score.error_m) > self.tolerance_m

    @property
    def corridor_mistakes(self) -> int:
        return sum(self.is_mistake(s) for s in self.scores)

    @property
    def groups(self) -> int:
        return len({s.grp for s in self.scores})

    @property
    def group_mistakes(self) -> int:
        return len({s.grp for s in self.scores if self.is_mistake(s)})

    @property
    def max_error_m(self) -> int:
        return max((abs(s.error_m) for s in self.scores), default=0)

    @property
    def mean_abs_error_m(self) -> float:
        return sum(abs(s.error_m) for s in self.scores) / max(1, len(self.scores))

    @property
    def median_length_error_m(self) -> float | None:
        """Median |length_m - truth| over the corridors (None without length_m)."""
        errors = [abs(e) for e in (s.fine_error_m for s in self.scores) if e is not None]
        return float(statistics.median(errors)) if errors else None

    @property
    def interval_coverage(self) -> float | None:
        """Share of corridors whose 90 % interval holds the true length."""
        covered = [c for c in (s.covered for s in self.scores) if c is not None]
        return sum(covered) / len(covered) if covered else None

    def metrics_table(self, run_id: str, truth_path: str | None = None) -> pa.Table:
        return make_table(
            "metrics",
            {
                "run_id": [run_id],
                "corridor_mistakes": [self.corridor_mistakes],
                "corridors": [len(self.scores)],
                "group_mistakes": [self.group_mistakes],
                "groups": [self.groups],
                "tolerance_m": [self.tolerance_m],
                "max_error_m": [self.max_error_m],
                "mean_abs_error_m": [self.mean_abs_error_m],
                "median_length_error_m": [self.median_length_error_m],
                "length_interval_coverage": [self.interval_coverage],
                "truth_path": [truth_path],
            },
        )


def evaluate_corridors(
    corridors: pa.Table, truth: Mapping[str, int], truth_source: str, tolerance_m: int = 0
) -> Evaluation:
    """Score a `corridors` table against truth lengths (which must name the same corridors)."""
    fine = [c for c in ("length_m", "length_lo_m", "length_hi_m") if c in corridors.column_names]
    rows = corridors.select(["corridor", "grp", "learned_length_m", "probability", *fine]).to_pylist()
    names = [r["corridor"] for r in rows]
    unknown = [c for c in truth if c not in names]
    if unknown:
        raise TruthError(f"{truth_source}: corridor {unknown[0]!r} was not learned in this run")
    missing = [c for c in names if c not in truth]
    if missing:
        raise TruthError(f"{truth_source}: no length for corridor {missing[0]!r}")
    scores = tuple(
        CorridorScore(r["corridor"], r["grp"], int(r["learned_length_m"]), truth[r["corridor"]],
                      float(r["probability"]), r.get("length_m"), r.get("length_lo_m"), r.get("length_hi_m"))
        for r in rows
    )
    return Evaluation(scores, tolerance_m)
