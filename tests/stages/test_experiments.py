"""One seed of the paper's experiment (`make paper` runs eight)."""

from __future__ import annotations

from stages.experiments import format_table, paper_experiment


def test_one_seed_of_table_1(koenig96, koenig96_truth):
    (row,) = paper_experiment(koenig96, koenig96_truth, [1])
    print(format_table([row], 21, 8))
    assert row.bw_states == 7712
    assert row.grow_bw_calls > 1 and row.grow_states < row.bw_states / 1.5
    # seed 1 is one the learners get right; a mistake here is a regression
    assert row.bw_corridor_mistakes == 0 and row.grow_corridor_mistakes == 0
