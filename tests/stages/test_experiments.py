"""The paper's experiment (`make paper`): its rows record what the learners did, and its
mistakes are counted as Table 1 counts them."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from pipeline.learn.grow_bw import learn
from pipeline.model.params import LengthBounds, ModelParams, factory_actuator_model, factory_sensor_model
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.topomap import parse_map
from pipeline.settings import Algorithm, LearnSettings
from pipeline.sim.sampling import sample_traces
from stages.experiments.table1 import format_table, paper_experiment, score_result

ELL = {
    "name": "ell",
    "nodes": {"A": {}, "B": {"openings": ["N"]}, "C": {"openings": ["S"]}, "D": {}},
    "corridors": {
        "c1": {"from": "A", "to": "B", "heading": "E"},
        "c2": {"from": "B", "to": "C", "heading": "E"},
        "c3": {"from": "C", "to": "D", "heading": "N"},
    },
}
ELL_TRUTH = {"c1": 3, "c2": 6, "c3": 4}


def peaked_model(topomap, truth, shift: dict[str, int]):
    """A learned model, as score_result sees it, whose most probable lengths are the truth
    plus `shift` per group (probability 0.9 there)."""
    bounds = {g.name: LengthBounds(2, 14, open_ended=False) for g in topomap.groups}
    pomdp = compile_pomdp(topomap, bounds)
    lengths = {}
    for g in topomap.groups:
        pmf = np.full(13, 0.1 / 12)
        pmf[truth[g.corridors[0]] + shift.get(g.name, 0) - 2] = 0.9
        lengths[g.name] = pmf
    return SimpleNamespace(pomdp=pomdp, params=ModelParams(lengths, factory_sensor_model(), factory_actuator_model()))


def test_mistakes_are_counted_per_corridor_and_per_group(koenig96, koenig96_truth):
    big = max(koenig96.groups, key=lambda g: len(g.corridors))
    assert len(big.corridors) > 1
    other = next(g for g in koenig96.groups if g is not big)
    result = peaked_model(koenig96, koenig96_truth, {big.name: 2, other.name: -1})
    exact = score_result(result, koenig96_truth)
    assert exact.corridor_mistakes == len(big.corridors) + len(other.corridors)
    assert exact.group_mistakes == 2 and exact.max_error_m == 2
    assert score_result(result, koenig96_truth, tolerance_m=1).corridor_mistakes == len(big.corridors)
    assert score_result(result, koenig96_truth, tolerance_m=2).corridor_mistakes == 0
    assert score_result(peaked_model(koenig96, koenig96_truth, {}), koenig96_truth).corridor_mistakes == 0


def test_rows_record_the_runs_they_describe():
    """Each row against the same learners run here on the same traces: right or wrong, the
    row must say what happened (on this small building some seeds end in mistakes)."""
    topomap = parse_map(ELL, source="ell.yaml")
    seeds = [1, 2, 3, 4, 5, 6]
    rows = paper_experiment(topomap, ELL_TRUTH, seeds, coverage=3)
    grow_settings = LearnSettings()
    bw_settings = replace(grow_settings, algorithm=Algorithm.BW, max_m=14, min_m=2)
    mistakes = []
    for seed, row in zip(seeds, rows):
        traces = [s.trace for s in sample_traces(topomap, ELL_TRUTH, np.random.default_rng(seed), coverage=3, name=f"s{seed}")]
        bw, grow = learn(topomap, traces, bw_settings), learn(topomap, traces, grow_settings)
        bw_score, grow_score = score_result(bw, ELL_TRUTH), score_result(grow, ELL_TRUTH)
        assert row.seed == seed and row.steps == sum(len(t) for t in traces)
        assert (row.bw_states, row.grow_states) == (bw.pomdp.n_states, grow.pomdp.n_states)
        assert (row.bw_iterations, row.grow_iterations, row.grow_bw_calls) == (bw.iterations, grow.iterations, len(grow.rounds))
        assert (row.bw_corridor_mistakes, row.grow_corridor_mistakes) == (bw_score.corridor_mistakes, grow_score.corridor_mistakes)
        assert (row.bw_group_mistakes, row.grow_group_mistakes) == (bw_score.group_mistakes, grow_score.group_mistakes)
        assert row.max_error_m == max(bw_score.max_error_m, grow_score.max_error_m)
        mistakes.append((bw_score.corridor_mistakes, grow_score.corridor_mistakes))
    clean_bw = sum(m[0] == 0 for m in mistakes)
    clean_grow = sum(m[1] == 0 for m in mistakes)
    assert f"Baum-Welch {clean_bw} of 6, GROW-BW {clean_grow} of 6" in format_table(rows, 3, 3)


def test_one_seed_on_koenig96_compares_the_papers_models(koenig96, koenig96_truth):
    (row,) = paper_experiment(koenig96, koenig96_truth, [2])
    print(format_table([row], 21, 8))
    full = compile_pomdp(koenig96, {g.name: LengthBounds(2, 14) for g in koenig96.groups}, q=LearnSettings().grow.q)
    assert row.bw_states == full.n_states == 7712
    assert row.grow_bw_calls > 1 and row.grow_states < row.bw_states / 1.5
    traces = sample_traces(koenig96, koenig96_truth, np.random.default_rng(2), name="s2")
    assert row.steps == sum(len(s.trace) for s in traces)
