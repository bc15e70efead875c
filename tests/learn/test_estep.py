"""The E-step in bounded memory: checkpoints are exact, windows nearly so, cores agree."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import ModelError
from pipeline.learn.estep import EStepPlan, e_step, plan_e_step
from pipeline.learn.ranges import initial_params
from pipeline.learn.inference import model_arrays
from pipeline.model.params import LengthBounds
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.traces import Trace
from pipeline.sim.sampling import sample_traces


@pytest.fixture(scope="module")
def problem(koenig96, koenig96_truth):
    rng = np.random.default_rng(11)
    traces = [s.trace for s in sample_traces(koenig96, koenig96_truth, rng, n_traces=2, coverage=3)]
    bounds = {g.name: LengthBounds(2, 12) for g in koenig96.groups}
    pomdp = compile_pomdp(koenig96, bounds)
    arrays = model_arrays(pomdp, initial_params(koenig96, bounds))
    return arrays, traces


def test_checkpoints_give_the_in_memory_posteriors(problem):
    arrays, traces = problem
    exact = e_step(arrays, traces, EStepPlan("memory"))
    for block in (7, 25, 60):
        ck = e_step(arrays, traces, EStepPlan("checkpoint", block=block))
        np.testing.assert_allclose(ck.xi, exact.xi, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ck.sensor, exact.sensor, rtol=1e-9, atol=1e-12)
        assert ck.log_likelihood == pytest.approx(exact.log_likelihood, rel=1e-12)
        assert ck.steps == exact.steps


def test_windows_are_close_and_closer_with_more_overlap(problem):
    arrays, traces = problem
    exact = e_step(arrays, traces, EStepPlan("memory"))
    ll_errors, count_errors = [], []
    for overlap in (10, 60, 200):
        win = e_step(arrays, traces, EStepPlan("window", block=80, overlap=overlap))
        assert win.steps == exact.steps
        ll_errors.append(abs(win.log_likelihood - exact.log_likelihood) / abs(exact.log_likelihood))
        count_errors.append(np.abs(win.xi - exact.xi).sum() / exact.xi.sum())
    print("relative log-likelihood errors", ll_errors, "count errors", count_errors)
    assert ll_errors[2] < 1e-3 and count_errors[2] < 0.02
    assert ll_errors[2] <= ll_errors[0] and count_errors[2] <= count_errors[0]


def test_threads_give_the_same_counts(problem):
    arrays, traces = problem
    one = e_step(arrays, traces, EStepPlan("window", block=90, overlap=50, workers=1))
    two = e_step(arrays, traces, EStepPlan("window", block=90, overlap=50, workers=2))
    np.testing.assert_array_equal(one.xi, two.xi)
    assert one.log_likelihood == two.log_likelihood


@pytest.mark.parametrize("plan", [EStepPlan("memory"), EStepPlan("checkpoint", block=9), EStepPlan("window", block=30, overlap=15)])
def test_an_unexplained_step_is_left_out_in_every_mode(plan):
    from tests.helpers import EXACT, dead_end_trace

    pomdp, params, _, start = dead_end_trace(5)
    params = type(params)(params.lengths, params.sensor, EXACT)
    arrays = model_arrays(pomdp, params)
    t = Trace("room", [0] * 12, np.full((12, 3), -1))
    counts = e_step(arrays, [t], plan, start)
    assert counts.dropped >= 1 and counts.steps + counts.dropped == 12
    assert np.isfinite(counts.log_likelihood)


def test_plans_follow_the_budget():
    assert plan_e_step(10_000, 120_000, 2_000, None).mode == "memory"
    assert plan_e_step(10_000, 120_000, 20_000, None, workers=2).mode == "window"  # 2 GiB default
    assert plan_e_step(10_000, 120_000, 1_000, 2_000, workers=2).mode == "memory"
    ck = plan_e_step(10_000, 120_000, 100_000, 300, workers=2, mode="checkpoint")
    assert ck.mode == "checkpoint" and ck.block == 317
    win, longer = (plan_e_step(10_000, 120_000, t, 300, workers=2) for t in (10**5, 10**6))
    assert win.mode == "window" and win.block > 500 and longer == win  # memory set by the window
    with pytest.raises(ModelError, match="checkpoints need"):
        plan_e_step(10_000, 120_000, 10**6, 50, workers=2, mode="checkpoint")
    with pytest.raises(ModelError, match="more than --memory-mb 5"):
        plan_e_step(10_000, 120_000, 10**6, 5, workers=2)


def test_a_big_model_gives_up_cores_before_the_budget():
    """243,536 states (a 100-corridor building's largest round) do not fit twice in
    2 GiB: the E-step runs on one core instead of failing."""
    two = plan_e_step(243_536, 2_500_000, 1_000, 2048, workers=2)
    assert two.workers == 1
    assert plan_e_step(10_000, 120_000, 1_000, 2048, workers=2).workers == 2
    with pytest.raises(ModelError, match="on 1 core"):
        plan_e_step(243_536, 2_500_000, 1_000, 500, workers=2)


def test_smoothing_in_blocks_equals_smoothing_in_memory(koenig96, koenig96_truth):
    from pipeline.learn.estep import smooth_blocks
    from pipeline.learn.inference import smooth

    rng = np.random.default_rng(3)
    trace = sample_traces(koenig96, koenig96_truth, rng, n_traces=1)[0].trace
    bounds = {g.name: LengthBounds(2, 12) for g in koenig96.groups}
    pomdp = compile_pomdp(koenig96, bounds)
    params = initial_params(koenig96, bounds)
    full = smooth(pomdp, params, trace).smoothed
    got = np.full_like(full, np.nan)

    def keep(first, gamma):
        got[first : first + len(gamma)] = gamma

    smooth_blocks(model_arrays(pomdp, params), trace, keep, block=13)
    np.testing.assert_allclose(got, full, atol=1e-12)
