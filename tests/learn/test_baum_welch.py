"""The extended Baum-Welch: a hand-worked answer, tying, priors, monotone EM, the monitor."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.learn.baum_welch import (
    ConvergenceMonitor,
    baum_welch,
    expected_counts,
    m_step,
)
from pipeline.learn.inference import log_likelihood
from pipeline.model.params import (
    Action,
    LengthBounds,
    ModelParams,
    Priors,
    Report,
    factory_actuator_model,
    factory_sensor_model,
)
from pipeline.model.pomdp import CORRIDOR_MODELS, compile_pomdp
from pipeline.model.topomap import Heading
from pipeline.model.traces import NO_READING, Trace
from pipeline.sim.sampling import sample_traces, true_model
from tests.helpers import EXACT, dead_end_trace, perfect_sensor, tied_map, tiny_map


def test_hand_worked_answer_and_the_coin_flip():
    """Three forward steps from J0 and then a wall ahead: the hallway is 3 m long."""
    pomdp, params, trace, start = dead_end_trace(3)
    stats = expected_counts(pomdp, params, [trace], start)
    np.testing.assert_allclose(stats.lengths, [0, 1, 0], atol=1e-12)
    frequency = m_step(pomdp, stats, Priors(), params)
    np.testing.assert_allclose(frequency.lengths["c0"], [0, 1, 0], atol=1e-12)
    # one observation and a Dirichlet prior of one pseudo-count per length: (n + a) / (N + A)
    bayes = m_step(pomdp, stats, Priors(lengths={"c0": np.ones(3)}), params)
    np.testing.assert_allclose(bayes.lengths["c0"], [0.25, 0.5, 0.25])




def test_tied_lengths_pool_both_ends_of_every_member():
    topomap = tied_map()
    pomdp = compile_pomdp(topomap, {"c1=c2": LengthBounds(2, 4, open_ended=False)})
    params = ModelParams({"c1=c2": np.full(3, 1 / 3)}, perfect_sensor(), EXACT)
    # from C westwards: 3 m to B (a door on the right), 3 m on to A and the wall
    reports = np.full((6, 3), Report.NOTHING)
    reports[2, 2] = Report.SMALL
    reports[-1, 0] = Report.WALL
    trace = Trace("west", [Action.FORWARD] * 6, reports)
    start = np.zeros(pomdp.n_states)
    start[4 * 2 + Heading.W] = 1.0
    stats = expected_counts(pomdp, params, [trace], start)
    np.testing.assert_allclose(stats.lengths, [0, 2, 0], atol=1e-9)


@st.composite
def tiny_problem(draw, corridor_model="parallel"):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    lengths = tuple(draw(st.lists(st.integers(1, 4), min_size=1, max_size=2)))
    topomap = tiny_map(lengths)
    bounds = {f"c{i}": LengthBounds(1, lmin + 2, True) for i, lmin in enumerate(lengths)}
    pomdp = compile_pomdp(topomap, bounds, q=0.3, corridor_model=corridor_model)
    params = ModelParams(
        {g: rng.dirichlet(np.ones(b.n_chains) * 2) for g, b in bounds.items()},
        rng.dirichlet(np.ones(5) * 2, size=(3, 3)),
        rng.dirichlet(np.ones(4) * 2, size=3),
    )
    traces = [
        Trace(f"t{i}", rng.integers(0, 3, n), rng.integers(0, 5, (n, 3)))
        for i, n in enumerate(rng.integers(5, 30, draw(st.integers(1, 3))))
    ]
    return pomdp, params, traces


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(CORRIDOR_MODELS).flatmap(tiny_problem))
def test_em_without_priors_never_lowers_the_likelihood(problem):
    """For linear corridors too: their hazard pooling is exact EM (pooling only the counts of
    leaving and entering as lengths, without those of going on, lowers it on some)."""
    pomdp, params, traces = problem
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the monitor warns on any drop
        fit = baum_welch(pomdp, params, traces, Priors(), max_iter=8, tol=0.0)
    history = np.array(fit.history)
    assert (np.diff(history) >= -1e-9 * np.abs(history[:-1]).max()).all()
    assert fit.log_likelihood == pytest.approx(sum(log_likelihood(pomdp, fit.params, t) for t in traces))


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(CORRIDOR_MODELS).flatmap(tiny_problem), st.floats(0.0, 20.0))
def test_every_distribution_sums_to_one(problem, strength):
    pomdp, params, traces = problem
    priors = Priors(
        lengths={g: strength * np.ones(b.n_chains) for g, b in pomdp.bounds.items()},
        sensor=strength * factory_sensor_model(),
        actuator=strength * factory_actuator_model(),
    )
    stats = expected_counts(pomdp, params, traces)
    assert (stats.lengths >= 0).all()
    new = m_step(pomdp, stats, priors, params)
    for pmf in new.lengths.values():
        assert pmf.sum() == pytest.approx(1.0) and (pmf >= 0).all()
    np.testing.assert_allclose(new.sensor.sum(axis=-1), 1.0)
    np.testing.assert_allclose(new.actuator.sum(axis=-1), 1.0)


def test_own_samples_are_explained_better_than_by_a_perturbed_model(koenig96, koenig96_truth, rng):
    traces = [s.trace for s in sample_traces(koenig96, koenig96_truth, rng, coverage=2)]
    pomdp, params = true_model(koenig96, koenig96_truth)
    own = sum(log_likelihood(pomdp, params, t) for t in traces)
    longer = {c: koenig96_truth[c] + (1 if c in ("c2", "c5", "c9") else 0) for c in koenig96_truth}
    wrong_pomdp, wrong_params = true_model(koenig96, longer)
    assert own > sum(log_likelihood(wrong_pomdp, wrong_params, t) for t in traces)
    noisier = ModelParams(params.lengths, params.sensor[:, :, ::-1].copy(), params.actuator)
    assert own > sum(log_likelihood(pomdp, noisier, t) for t in traces)


def test_monitor_warns_on_a_drop_and_stops_at_tolerance_or_cap():
    monitor = ConvergenceMonitor(tol=0.1, max_iter=5)
    monitor.report(-10.0)
    monitor.report(-5.0)
    assert not monitor.done
    with pytest.warns(RuntimeWarning, match="EM objective dropped by 1"):
        monitor.report(-6.0)
    monitor.report(-5.95)
    assert monitor.converged and monitor.iterations == 3
    capped = ConvergenceMonitor(tol=0.0, max_iter=2)
    for value in (-3.0, -2.0, -1.0):
        capped.report(value)
    assert capped.done and not capped.converged


def test_a_step_no_state_explains_is_left_out():
    # five forward steps into a 4 m dead end at most: step 4 cannot happen; the rest is learned
    pomdp, params, _, start = dead_end_trace(5)
    params = ModelParams(params.lengths, params.sensor, EXACT)
    reports = np.full((6, 3), NO_READING)
    trace = Trace("room", [Action.FORWARD] * 6, reports)
    stats = expected_counts(pomdp, params, [trace], start)
    assert stats.dropped >= 1 and stats.steps == 6 - stats.dropped
    assert np.isfinite(stats.log_likelihood)
