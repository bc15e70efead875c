"""Findings of `growbw check`: what they say, their table and their printed form."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import pyarrow as pa

from pipeline.check.edits import MapEdit
from pipeline.check.thresholds import describe_threshold
from pipeline.tables import make_table

__all__ = ["KINDS", "CheckResult", "Finding", "check_summary", "format_findings", "map_issues_table", "one_line"]

KINDS = (
    "missing_opening", "extra_opening", "unmapped_passage", "wrong_heading", "length_conflict",
    "map_mismatch",
)


@dataclass(frozen=True)
class Finding:
    """One place where the map and the logs disagree, and the edit that would reconcile them.

    evidence_bits: log2 of how much better the logs are explained with `edit` than without.
    sites: the (node, side) pairs the edit touches, so that two explanations of the same
        evidence are not both reported.
    """

    kind: str
    place: str
    heading: str | None
    evidence_bits: float
    detail: str
    suggestion: str
    edit: MapEdit | None = None
    sites: frozenset[tuple[str, str]] = frozenset()


@dataclass(frozen=True)
class CheckResult:
    """The ranked findings above the threshold, every scored candidate, and information."""

    findings: tuple[Finding, ...]
    candidates: tuple[Finding, ...]
    unused_corridors: tuple[str, ...]
    threshold_bits: float | None
    """The threshold every finding needed; None: each kind's calibrated one."""
    nats_per_step: float
    wall_open_rate: float
    """How often the side sensors report an opening beside the map's walls (learned)."""
    seconds: float
    mismatch_bits: float = 0.0
    """What the logs gain from the learned model over its definite building beyond what the
    model's own samples gain (`map_mismatch` above `MISMATCH_BITS`), bits."""
    notes: tuple[str, ...] = field(default=())

    @property
    def fits(self) -> bool:
        return not self.findings


def map_issues_table(result: CheckResult, run_id: str) -> pa.Table:
    """The `map_issues` table (CONTRACT section 5), one row per finding, rank 1 strongest."""
    rows = result.findings
    return make_table(
        "map_issues",
        {
            "run_id": [run_id] * len(rows),
            "rank": list(range(1, len(rows) + 1)),
            "kind": [f.kind for f in rows],
            "place": [f.place for f in rows],
            "heading": [f.heading for f in rows],
            "evidence_bits": [round(f.evidence_bits, 3) for f in rows],
            "detail": [f.detail for f in rows],
            "suggestion": [f.suggestion for f in rows],
        },
    )


def check_summary(result: CheckResult) -> str:
    """`map check: 2 findings (strongest: missing_opening at W4 N, 38 bits)`, or
    `map check: the map fits the logs`."""
    if result.fits:
        return "map check: the map fits the logs"
    top = result.findings[0]
    where = f" at {top.place}" + (f" {top.heading}" if top.heading else "") if top.place else ""
    n = len(result.findings)
    return f"map check: {n} finding{'s' if n != 1 else ''} (strongest: {top.kind}{where}, {top.evidence_bits:.0f} bits)"


def one_line(result: CheckResult, run_dir: object) -> str:
    """`map check: 2 findings (strongest: missing_opening at W4 N, 38 bits): growbw check DIR`."""
    if result.fits:
        return f"{check_summary(result)} (growbw check {run_dir})"
    return f"{check_summary(result)}: growbw check {run_dir}"


def format_findings(result: CheckResult, rows: Sequence[Finding] | None = None) -> str:
    """The printed table of findings, then the unused corridors as information."""
    rows = result.findings if rows is None else rows
    lines = []
    if rows:
        lines.append(f"{'rank':>4}  {'kind':<16} {'place':<10} {'side':<4} {'bits':>7}  suggestion")
        for rank, f in enumerate(rows, start=1):
            lines.append(
                f"{rank:>4}  {f.kind:<16} {f.place:<10} {f.heading or '':<4} {f.evidence_bits:>7.1f}  {f.suggestion}"
            )
            lines.append(f"{'':>6}{f.detail}")
    else:
        lines.append(f"the map fits the logs: no finding above {describe_threshold(result.threshold_bits)}")
    if result.unused_corridors:
        lines.append(
            "information: never traversed, so no evidence either way: "
            + ", ".join(result.unused_corridors)
        )
    lines.extend(result.notes)
    lines.append(
        f"log-likelihood {result.nats_per_step * 1.4427:.3f} bits/step; openings seen beside "
        f"{100 * result.wall_open_rate:.1f} % of the map's walls; the logs need spread lengths and "
        f"unreliable actions {result.mismatch_bits:.1f} bits more than the model's own samples do; "
        f"checked in {result.seconds:.1f} s"
    )
    return "\n".join(lines)
