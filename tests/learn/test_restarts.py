"""Several starts, proposed from the data and closed by the map's loops; the best kept."""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.learn.restarts import (
    answer_log_prior,
    learn_robust,
    propose_start,
    straight_runs_m,
)
from pipeline.model.geometry import loop_constraints
from pipeline.model.params import Action
from pipeline.model.topomap import parse_map
from pipeline.model.traces import Trace
from pipeline.settings import LearnSettings
from pipeline.sim.sampling import sample_traces
from tests.helpers import two_corridor_map

F, L = Action.FORWARD, Action.TURN_LEFT


def _rectangle():
    return parse_map({
        "name": "rect",
        "nodes": {"A": {}, "B": {}, "C": {}, "D": {"openings": ["N"]}},
        "corridors": {
            "s": {"from": "A", "to": "B", "heading": "E"},
            "e": {"from": "B", "to": "C", "heading": "N"},
            "n": {"from": "D", "to": "C", "heading": "E"},
            "w": {"from": "A", "to": "D", "heading": "N"},
        },
    })


def test_straight_runs_are_the_forward_stretches_between_turns():
    actions = [F] * 5 + [L] + [F, F] + [L] + [F] * 3
    trace = Trace("t", actions, np.full((len(actions), 3), -1))
    assert straight_runs_m([trace]).tolist() == [5, 3]
    assert straight_runs_m([trace], min_m=1).tolist() == [5, 2, 3]


def test_hypotheses_close_the_loops_of_the_map():
    topomap = _rectangle()
    constraints = loop_constraints(topomap)
    rng = np.random.default_rng(0)
    runs = np.array([4, 5, 9, 12, 13])
    for _ in range(10):
        start = propose_start(topomap, runs, rng, LearnSettings(), constraints)
        assert constraints.satisfied(start)
        assert start["s"] == start["n"] and start["e"] == start["w"]


def test_the_prior_of_an_answer_penalises_open_loops_and_far_sketches():
    topomap = _rectangle()
    constraints = loop_constraints(topomap)
    closed = {"s": 10, "e": 6, "n": 10, "w": 6}
    assert answer_log_prior(topomap, closed, LearnSettings(use_xy=False), constraints) == 0.0
    open_by_2 = {**closed, "n": 12}
    assert answer_log_prior(topomap, open_by_2, LearnSettings(use_xy=False), constraints) == -2.0
    sketched = two_corridor_map(sketch_m=10)  # spread 20 %: sigma 2 m
    none = loop_constraints(sketched)
    assert answer_log_prior(sketched, {"c1": 10, "c2": 3}, LearnSettings(), none) == 0.0
    assert answer_log_prior(sketched, {"c1": 14, "c2": 3}, LearnSettings(), none) == -2.0


def test_restarts_are_reproducible_with_the_seed_and_keep_the_most_likely():
    topomap = two_corridor_map()
    truth = {"c1": 7, "c2": 4}
    traces = [s.trace for s in sample_traces(topomap, truth, np.random.default_rng(5), n_traces=2, coverage=2)]
    settings = LearnSettings(use_xy=False, starts=3, seed=11)
    first, again = learn_robust(topomap, traces, settings), learn_robust(topomap, traces, settings)
    assert [r.start for r in first.starts] == [r.start for r in again.starts]
    assert first.starts[0].start is None and 2 <= len(first.starts) <= 3
    best = max(first.starts, key=lambda r: r.score)
    if len(first.starts) < 3:  # stopped early: a hypothesis confirmed the best answer
        assert sum(dict(r.lengths) == dict(best.lengths) for r in first.starts) >= 2
    assert first.result.log_likelihood == best.log_likelihood
    assert first.result.log_likelihood == again.result.log_likelihood
    other = learn_robust(topomap, traces, LearnSettings(use_xy=False, starts=3, seed=12))
    assert [r.start for r in other.starts[1:]] != [r.start for r in first.starts[1:]]


def _records(robust):
    return [(r.start, dict(r.lengths), r.log_likelihood, r.fixed_log_likelihood, r.log_prior) for r in robust.starts]


def test_starts_run_side_by_side_take_the_same_starts_to_the_same_answer():
    """On two cores the next start's run goes beside the current one: the starts taken,
    their order, every run's result and the choice are those of one run after another."""
    topomap = _rectangle()
    truth = {"s": 9, "e": 5, "n": 9, "w": 5}
    traces = [s.trace for s in sample_traces(topomap, truth, np.random.default_rng(3), n_traces=2, coverage=2)]
    for starts, seed in ((4, 1), (6, 2)):
        settings = LearnSettings(use_xy=False, starts=starts, seed=seed)
        heard: dict[int, list[str]] = {1: [], 2: []}
        alone = learn_robust(topomap, traces, _with(settings, 1), progress=heard[1].append)
        beside = learn_robust(topomap, traces, _with(settings, 2), progress=heard[2].append)
        assert _records(alone) == _records(beside)
        assert alone.chosen == beside.chosen
        assert heard[1] == heard[2]  # what each run said, in the order of one after another


def _with(settings: LearnSettings, workers: int) -> LearnSettings:
    return dataclasses.replace(settings, workers=workers)
