"""How reports become traces: short off-map stretches bridged, long ones cut."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pipeline.learn.evidence import bridged_pieces
from pipeline.model.params import Action, Report
from pipeline.model.traces import NO_READING, Trace


def _log(usable: list[bool]) -> Trace:
    n = len(usable)
    reports = np.full((n, 3), Report.WALL)
    actions = np.where(np.arange(n) % 5 == 4, Action.TURN_LEFT, Action.FORWARD)
    return Trace("log", actions, reports, np.arange(n) * 10, np.asarray(usable))


def test_a_short_stretch_is_bridged_with_no_evidence_and_its_actions_kept():
    usable = [True] * 6 + [False] * 3 + [True] * 6
    log = _log(usable)
    (piece,) = bridged_pieces(log, max_gap_steps=3)
    assert len(piece) == len(log)
    np.testing.assert_array_equal(piece.actions, log.actions)
    assert (piece.reports[6:9] == NO_READING).all()
    assert (piece.reports[:6] == Report.WALL).all() and (piece.reports[9:] == Report.WALL).all()


def test_a_long_stretch_cuts_the_log():
    usable = [True] * 6 + [False] * 4 + [True] * 6
    pieces = bridged_pieces(_log(usable), max_gap_steps=3)
    assert [len(p) for p in pieces] == [6, 6]
    assert [int(p.t_ns[0]) for p in pieces] == [0, 100]


@given(st.lists(st.booleans(), min_size=1, max_size=40))
def test_no_bridging_is_the_usable_pieces(usable):
    log = _log(usable)
    plain = log.usable_pieces()
    bridged = bridged_pieces(log, max_gap_steps=0)
    assert [(p.name, len(p)) for p in bridged] == [(p.name, len(p)) for p in plain]


@given(st.lists(st.booleans(), min_size=1, max_size=40), st.integers(0, 5))
def test_every_usable_step_of_a_long_enough_run_is_kept_with_its_reports(usable, gap):
    log = _log(usable)
    kept = {int(t) for p in bridged_pieces(log, gap) for t, ok in zip(p.t_ns, p.reports[:, 0] != NO_READING) if ok}
    in_runs = {int(log.t_ns[k]) for a, b in log.usable_spans(2) for k in range(a, b)}
    assert in_runs <= kept
    assert kept <= {int(log.t_ns[k]) for k in np.flatnonzero(log.usable)}
