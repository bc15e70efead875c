"""Traces sampled from the true-length POMDP, and the routes behind them."""

from __future__ import annotations

import numpy as np

from pipeline.sim.routes import corridor_between, coverage_walk
from pipeline.sim.sampling import sample_traces, true_model


def test_coverage_walk_traverses_every_corridor(koenig96, rng):
    for times in (1, 2):
        walk = coverage_walk(koenig96, "C3", rng, times=times)
        used = [corridor_between(koenig96, a, b) for a, b in zip(walk, walk[1:])]
        assert all(used.count(c) >= times for c in koenig96.corridors)


def test_two_traces_cover_every_corridor_from_random_starts(koenig96, koenig96_truth, rng):
    sampled = sample_traces(koenig96, koenig96_truth, rng)
    pomdp, _ = true_model(koenig96, koenig96_truth)
    assert len(sampled) == 2 and sampled[0].start_state != sampled[1].start_state
    names = list(koenig96.corridors)
    visited = set()
    for s in sampled:
        assert len(s.trace) == len(s.states)
        cells = pomdp.locations.corridor[s.states // 4]
        visited |= {names[c] for c in cells if c >= 0}
        # every step's true state is consistent with the reported action
        t = pomdp.transitions
        prev = s.start_state
        for action, state in zip(s.trace.actions, s.states):
            row = int(action) * pomdp.n_states + prev
            assert state in t.dst[t.row_ptr[row] : t.row_ptr[row + 1]]
            prev = state
    assert visited == set(names)


def test_sampling_is_reproducible(koenig96, koenig96_truth):
    a = sample_traces(koenig96, koenig96_truth, np.random.default_rng(5))
    b = sample_traces(koenig96, koenig96_truth, np.random.default_rng(5))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.trace.actions, y.trace.actions)
        np.testing.assert_array_equal(x.trace.reports, y.trace.reports)
