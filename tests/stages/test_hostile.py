"""`python -m stages.hostile`: a few of its cases, the fast ones, through the real CLI."""

from __future__ import annotations

from pathlib import Path

import pytest

from stages.hostile import CASES, run_case

FAST = ("alias-bomb", "fifo-log", "memory-1")


@pytest.mark.parametrize("name", FAST)
def test_fast_hostile_cases_are_refused_in_one_line_in_time(tmp_path: Path, name: str) -> None:
    case = next(c for c in CASES if c.name == name)
    outcome = run_case(case, tmp_path, timeout_s=60)
    assert outcome.status == 2, outcome
    assert outcome.ok, outcome
    # within the default budget: a child's peak counts the test process it was forked from
    # (Linux keeps the pre-exec high-water mark), which grows as the suite runs
    assert outcome.peak_mb < 2048 and outcome.seconds < 60
    assert str(tmp_path) in outcome.last_line or name == "memory-1"  # names the file


def test_every_case_has_a_distinct_name_and_says_what_it_is() -> None:
    names = [c.name for c in CASES]
    assert len(set(names)) == len(names) and all(c.what for c in CASES)
    assert {"fifo-fleet", "alias-bomb", "bad-chunk", "wide-scans", "big-map", "jump-1e9"} <= set(names)
