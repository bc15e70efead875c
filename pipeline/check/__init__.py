"""The map linter (`growbw check`): where a topological map disagrees with the logs a run
learned from, ranked by evidence in bits, with the edit that would fix each finding."""

from pipeline.check.edits import MapEdit, edited_map, write_fixed_map
from pipeline.check.findings import (
    KINDS,
    CheckResult,
    Finding,
    check_summary,
    format_findings,
    map_issues_table,
    one_line,
)
from pipeline.check.linter import (
    MISMATCH_BITS,
    CheckSettings,
    check_map,
)
from pipeline.check.thresholds import KIND_THRESHOLD_BITS, THRESHOLD_BITS, needs_bits

__all__ = [
    "KINDS",
    "KIND_THRESHOLD_BITS",
    "MISMATCH_BITS",
    "THRESHOLD_BITS",
    "CheckResult",
    "CheckSettings",
    "Finding",
    "MapEdit",
    "check_map",
    "check_summary",
    "edited_map",
    "format_findings",
    "map_issues_table",
    "needs_bits",
    "one_line",
    "write_fixed_map",
]
