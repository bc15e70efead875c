"""Lengths finer than a metre: traversals read off a route, their mean and its interval."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pipeline.model.params import Action, LengthBounds
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.topomap import Heading
from pipeline.model.traces import NO_READING, Trace
from pipeline.results.fine_lengths import (
    OPENING_SD_M,
    STEP_SD_M,
    TURN_SD_M,
    Traversal,
    fine_length,
    length_from_distribution,
    traversals,
)
from tests.helpers import tiny_map


def _state(pomdp, heading: Heading, node: int = -1, corridor: int = -1, position: int = 0) -> int:
    loc = pomdp.location
    at = (pomdp.locations.node[loc] == node) & (pomdp.locations.corridor[loc] == corridor) & (pomdp.heading == heading)
    if corridor >= 0:
        at &= pomdp.locations.position_m[loc] == position
    return int(np.flatnonzero(at)[0])


def _hall():
    """J0 - c0 (3 m) - J1 - c1 (2 m) - J2, eastwards."""
    topomap = tiny_map((3, 2), openings=False)
    return compile_pomdp(topomap, {"c0": LengthBounds(3, 3, open_ended=False), "c1": LengthBounds(2, 2, open_ended=False)})


def _trace(actions, odometer, opening=None) -> Trace:
    n = len(actions)
    return Trace("t", actions, np.full((n, 3), NO_READING), odometer_m=odometer,
                 opening_m=np.full(n, np.nan) if opening is None else opening)


def test_a_traversal_from_turn_to_turn_is_the_odometer_between_the_turns():
    pomdp = _hall()
    e = Heading.E
    route = [
        _state(pomdp, e, node=0), _state(pomdp, e, corridor=0, position=1), _state(pomdp, e, corridor=0, position=2),
        _state(pomdp, e, node=1), _state(pomdp, Heading.N, node=1),
    ]
    actions = [Action.TURN_LEFT, Action.FORWARD, Action.FORWARD, Action.FORWARD, Action.TURN_LEFT]
    found = traversals(pomdp, _trace(actions, [10.0, 11.0, 12.0, 13.0, 13.4]), np.array(route))
    assert [t.corridor for t in found] == ["c0"]
    assert math.isclose(found[0].length_m, 3.4)
    assert found[0].sd_m > math.sqrt(2) * TURN_SD_M


def test_a_pass_through_a_node_is_placed_by_the_opening_seen_there_else_by_its_step():
    pomdp = _hall()
    e = Heading.E
    route = [
        _state(pomdp, e, node=0), _state(pomdp, e, corridor=0, position=1), _state(pomdp, e, corridor=0, position=2),
        _state(pomdp, e, node=1), _state(pomdp, e, corridor=1, position=1), _state(pomdp, e, node=2),
    ]
    actions = [Action.TURN_RIGHT] + [Action.FORWARD] * 5
    odometer = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    opening = np.full(6, np.nan)
    opening[4] = 3.3  # J1's crossing, seen 0.3 m past the step that reached it
    found = traversals(pomdp, _trace(actions, odometer, opening), np.array(route))
    assert [(t.corridor, round(t.length_m, 6)) for t in found] == [("c0", 3.3), ("c1", 1.7)]
    assert math.isclose(found[1].sd_m, math.sqrt(OPENING_SD_M**2 + STEP_SD_M**2 + 0.02**2 * 1.7))


def test_no_traversal_without_odometry_or_across_an_unexplained_step():
    pomdp = _hall()
    e = Heading.E
    route = np.array([_state(pomdp, e, node=0), _state(pomdp, e, corridor=0, position=1), -1,
                      _state(pomdp, e, node=1)])
    actions = [Action.TURN_LEFT] + [Action.FORWARD] * 3
    assert traversals(pomdp, _trace(actions, [0.0, 1.0, 2.0, 3.0]), route) == []
    full = np.array([_state(pomdp, e, node=0), _state(pomdp, e, corridor=0, position=1),
                     _state(pomdp, e, corridor=0, position=2), _state(pomdp, e, node=1)])
    assert traversals(pomdp, Trace("t", actions, np.full((4, 3), NO_READING)), full) == []


def test_the_90_percent_interval_holds_the_truth_about_90_percent_of_the_time():
    """Traversals drawn as a robot makes them (turns spread about the node, a pass placed
    to its metre, odometry noise per metre), one mislocalised now and then: the interval
    must hold the true length in 85-97 % of 600 draws, and the mean be unbiased."""
    rng = np.random.default_rng(7)
    truth, hits, errors = 7.37, 0, []
    for _ in range(600):
        measured = []
        for _ in range(int(rng.integers(1, 7))):
            ends = rng.choice(["turn", "step"], size=2, p=[0.7, 0.3])
            noise = sum(rng.normal(0, TURN_SD_M) if e == "turn" else rng.uniform(-0.5, 0.5) for e in ends)
            sd = math.sqrt(sum(TURN_SD_M**2 if e == "turn" else STEP_SD_M**2 for e in ends) + 0.02**2 * truth)
            length = truth + noise + rng.normal(0, 0.02 * math.sqrt(truth))
            if rng.random() < 0.05:
                length += rng.choice([-3.0, 4.0])  # a pass put in the wrong corridor
            measured.append(Traversal("c", length, sd))
        got = fine_length(measured)
        assert got is not None and got.lo_m <= got.length_m <= got.hi_m
        hits += got.lo_m <= truth <= got.hi_m
        errors.append(got.length_m - truth)
    assert 0.85 <= hits / 600 <= 0.97, hits / 600
    assert abs(float(np.mean(errors))) < 0.03


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8).filter(lambda w: sum(w) > 1e-6),
    st.integers(1, 30),
    st.booleans(),
)
def test_a_length_from_the_distribution_alone_lies_in_its_interval_and_its_range(weights, lmin, open_ended):
    assume(not open_ended or lmin + len(weights) - 1 >= 2)  # an open-ended chain needs a cell to loop in
    pmf = np.array(weights) / sum(weights)
    bounds = LengthBounds(lmin, lmin + len(pmf) - 1, open_ended=open_ended)
    got = length_from_distribution(pmf, bounds, q=0.5)
    assert got.traversals == 0
    assert lmin - 0.5 <= got.lo_m <= got.length_m <= got.hi_m
    if not open_ended:
        assert got.hi_m <= bounds.lmax + 0.5


def test_a_sure_length_from_the_distribution_is_its_metre():
    got = length_from_distribution(np.array([0.0, 1.0, 0.0]), LengthBounds(4, 6, open_ended=False), q=0.5)
    assert (got.length_m, round(got.lo_m, 6), round(got.hi_m, 6)) == (5.0, 4.55, 5.45)


def test_turns_that_cancel_are_no_corner():
    """A robot weaving through a node (a right turn, then a left) has not turned there onto
    another corridor: the node is placed by the crossing's mouth, not by the first turn; a
    real corner (one turn) or a turn round (two) still places it."""
    from pipeline.results.fine_lengths import _visit

    def visit(turns: list[Action]):
        actions = np.array([Action.FORWARD, *turns, Action.FORWARD], dtype=np.int8)
        n = len(actions)
        odometer = np.array([10.0] + [10.0] * len(turns) + [11.0])
        opening = np.full(n, np.nan)
        opening[-1] = 11.5  # the crossing corridor's mouth, seen beside the robot
        trace = Trace("t", actions, np.full((n, 3), NO_READING, dtype=np.int8), odometer_m=odometer, opening_m=opening)
        return _visit(0, 0, n - 1, trace)

    weave = visit([Action.TURN_RIGHT, Action.TURN_LEFT])
    assert (weave.centre_m, weave.sd_m) == (11.5, OPENING_SD_M)
    for turns in ([Action.TURN_RIGHT], [Action.TURN_LEFT, Action.TURN_LEFT]):
        corner = visit(turns)
        assert (corner.centre_m, corner.sd_m) == (10.0, TURN_SD_M)
