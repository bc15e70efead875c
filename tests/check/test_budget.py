"""The map check's budget is E-step work, not time: the same edits are scored on any
number of cores and under any load."""

from __future__ import annotations

import copy
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.check import CheckSettings, check_map
from pipeline.check.budget import FLOOR_WORK, Work, check_budget, in_order, learning_work
from pipeline.learn.grow_bw import learn
from pipeline.model.topomap import parse_map
from pipeline.settings import LearnSettings
from pipeline.sim.sampling import sample_traces
from tests.helpers import SPUR_BUILDING, SPUR_TRUTH


def _kept_one_by_one(costs: list[float], budget: float, share: float, always: int) -> int:
    """How many items a one-at-a-time run keeps: each starts while fewer than `always`
    were kept or the work before it is below share * budget."""
    done = 0.0
    for k, cost in enumerate(costs):
        if k >= always and done >= share * budget:
            return k
        done += cost
    return len(costs)


@settings(max_examples=60, deadline=None)
@given(
    costs=st.lists(st.floats(0.0, 10.0), min_size=0, max_size=12),
    budget=st.floats(0.0, 60.0),
    always=st.integers(0, 4),
    workers=st.integers(1, 4),
)
def test_the_items_kept_do_not_depend_on_the_number_of_workers(costs, budget, always, workers) -> None:
    work = Work(budget)
    kept = in_order(
        lambda k: costs[k], list(range(len(costs))), workers, work, cost=lambda c: c,
        may_start=lambda k: k < always or work.within(0.9),
    )
    expected = _kept_one_by_one(costs, budget, 0.9, always)
    assert [k for k, _ in kept] == list(range(expected))
    assert work.done == sum(costs[:expected])


def test_no_budget_keeps_everything() -> None:
    work = Work(None, done=1e30)
    kept = in_order(lambda x: x, [1.0, 2.0, 3.0], 2, work, cost=lambda c: c, may_start=lambda k: work.within(0.1))
    assert [x for x, _ in kept] == [1.0, 2.0, 3.0]


def test_learning_work_counts_forward_and_backward_per_iteration() -> None:
    assert learning_work(100 * 2 + 50 * 1, steps=10) == 3.0 * 10 * (200 + 50)
    assert learning_work(0, steps=10) == 0.0


def test_the_budget_is_the_learning_work_at_least_the_floor() -> None:
    assert check_budget(None) is None  # a run learned before its work was recorded: no budget
    assert check_budget(1.0) == FLOOR_WORK
    assert check_budget(10 * FLOOR_WORK) == 10 * FLOOR_WORK


def test_a_loaded_machine_scores_the_same_edits() -> None:
    """The check of one run, once alone on one core and once on two cores beside a busy
    thread: the same candidates with the same evidence."""
    topomap = parse_map(copy.deepcopy(SPUR_BUILDING), source="test.yaml")
    rng = np.random.default_rng(3)
    traces = [s.trace for s in sample_traces(topomap, SPUR_TRUTH, rng, n_traces=1, coverage=3)]
    one = LearnSettings(seed=3, workers=1, iterations=30)
    result = learn(topomap, traces, one)
    unit = result.pomdp.n_transitions * sum(len(t) for t in traces)  # a forward pass
    budget = CheckSettings(budget_work=50 * unit)  # binds in the shortlist and again in the scores
    alone = check_map(result.pomdp, result.params, traces, one, budget)
    unbounded = check_map(result.pomdp, result.params, traces, one)
    assert 0 < len(alone.candidates) < len(unbounded.candidates)

    stop = threading.Event()

    def busy() -> None:
        while not stop.is_set():
            sum(range(10_000))
            time.sleep(0)

    load = threading.Thread(target=busy)
    load.start()
    try:
        loaded = check_map(result.pomdp, result.params, traces, LearnSettings(seed=3, workers=2, iterations=30), budget)
    finally:
        stop.set()
        load.join()
    assert [(c.kind, c.place, c.heading, round(c.evidence_bits, 6)) for c in alone.candidates] == [
        (c.kind, c.place, c.heading, round(c.evidence_bits, 6)) for c in loaded.candidates
    ]


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_a_stop_decided_on_the_results_kept_is_the_same_on_any_number_of_workers(workers: int) -> None:
    """`kept` is told each result as it is kept, in order, before the next may start: a
    stop that rests on them (a fold's fresh learns ending once one edit makes the map
    fit) keeps the same items however many run at a time."""
    told: list[int] = []
    stopped = [False]

    def keep(k: int, result: int) -> None:
        told.append(k)
        stopped[0] = stopped[0] or result == 3

    out = in_order(lambda x: x, list(range(10)), workers, Work(None), cost=lambda r: 0.0,
                   may_start=lambda k: not stopped[0], kept=keep)
    assert [item for item, _ in out] == [0, 1, 2, 3]
    assert told == [0, 1, 2, 3]
