"""The linear corridor model: one chain of lmax - 1 cells per corridor, leaving by hazards.

Oracles: the forward steps across a corridor follow p(l) and the geometric tail both ways;
sizes by counting; forward-backward against brute force; hand-worked counts; a small building
learned exactly by both models. (Rows being distributions and EM never lowering the
likelihood are tested for both models in test_pomdp and test_baum_welch.)
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.learn.baum_welch import expected_counts, m_step
from pipeline.learn.grow_bw import LearnSettings, learn
from pipeline.learn.inference import smooth
from pipeline.model.params import Action, LengthBounds, ModelParams, Priors, Report
from pipeline.model.pomdp import compile_pomdp, length_hazards, lengths_from_hazards
from pipeline.model.topomap import Heading
from pipeline.model.traces import Trace
from pipeline.sim.sampling import sample_traces, true_model
from tests.helpers import (
    EXACT,
    arrival_steps,
    brute_force,
    expected_linear_size,
    node_state,
    params_for,
    perfect_sensor,
    random_params,
    successors,
    tied_map,
    tiny_map,
    two_corridor_map,
)


def test_hazards_and_lengths_are_inverse():
    pmf = np.array([0.1, 0.0, 0.3, 0.6])
    leave, go_on = length_hazards(pmf)
    np.testing.assert_allclose(leave, [0.1, 0.0, 0.3 / 0.9, 1.0])
    np.testing.assert_allclose(leave + go_on, 1.0)
    np.testing.assert_allclose(lengths_from_hazards(leave), pmf)
    # no mass left from some length on: the robot leaves there
    leave, go_on = length_hazards(np.array([0.5, 0.5, 0.0, 0.0]))
    np.testing.assert_allclose(leave, [0.5, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(go_on, [0.5, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("q", [0.05, 0.5])
@pytest.mark.parametrize(
    "bounds", [LengthBounds(2, 5, True), LengthBounds(1, 4, True), LengthBounds(3, 6, False),
               LengthBounds(1, 1, False)],
)
def test_the_forward_steps_across_follow_p_and_the_geometric_tail_both_ways(bounds, q):
    """p(l) for l in [lmin, lmax), then p(lmax-chain) (1 - Q) Q^(l - lmax) (closed: p(lmax))."""
    pomdp = compile_pomdp(tiny_map((4,)), {"c0": bounds}, q=q, corridor_model="linear")
    pmf = np.arange(1.0, bounds.n_chains + 1) ** 2
    pmf /= pmf.sum()
    values = pomdp.transition_values(params_for(pomdp, lengths={"c0": pmf}))
    expected = np.zeros(40)
    expected[bounds.lmin : bounds.lmax] = pmf[:-1]
    if bounds.open_ended:
        tail = np.arange(bounds.lmax, 40)
        expected[tail] = pmf[-1] * (1 - q) * q ** (tail - bounds.lmax)
    else:
        expected[bounds.lmax] = pmf[-1]
    for start, heading in (("J0", Heading.E), ("J1", Heading.W)):
        arrived = arrival_steps(pomdp, values, node_state(pomdp, start, heading))
        np.testing.assert_allclose(arrived, expected, atol=1e-12)


def test_turning_around_inside_the_chain_forgets_the_length():
    """Two metres in from J1, turn around: the parallel chains bring the robot back to J1 in
    exactly two steps, the linear chain only in as many as the hazards say."""
    back = {}
    for model in ("parallel", "linear"):
        pomdp = compile_pomdp(tiny_map((5,)), {"c0": LengthBounds(3, 6, False)}, corridor_model=model)
        values = pomdp.transition_values(params_for(pomdp))
        belief = {node_state(pomdp, "J1", Heading.W): 1.0}
        for action in (Action.FORWARD, Action.FORWARD, Action.TURN_LEFT, Action.TURN_LEFT):
            nxt: dict[int, float] = {}
            for s, p in belief.items():
                for d, v in successors(pomdp, values, s, action).items():
                    nxt[d] = nxt.get(d, 0.0) + p * v
            belief = nxt
        assert all(pomdp.heading[s] == Heading.E for s in belief)
        back[model] = sum(p * arrival_steps(pomdp, values, s) for s, p in belief.items())
    np.testing.assert_allclose(back["parallel"][2], 1.0)
    # linear: from cell l - 2 of an unknown l in 3..6 the robot facing J1 leaves with the
    # hazards of the lengths beyond its position, not after two steps
    assert back["linear"].sum() == pytest.approx(1.0)
    assert back["linear"][2] < 0.6 and back["linear"][1] > 0.2


def test_states_grow_linearly_in_lmax(koenig96):
    sizes = {}
    for lmax in (6, 10, 14):
        for lmin in (2, 5):
            bounds = {g.name: LengthBounds(lmin, lmax) for g in koenig96.groups}
            pomdp = compile_pomdp(koenig96, bounds, corridor_model="linear")
            assert (pomdp.n_states, pomdp.n_transitions) == expected_linear_size(koenig96, bounds)
            assert pomdp.corridor_model == "linear"
            sizes[lmin, lmax] = pomdp.n_states
    corridors, nodes = len(koenig96.corridors), len(koenig96.nodes)
    for (lmin, lmax), states in sizes.items():
        assert states == 4 * (nodes + corridors * (lmax - 1))  # lmin does not matter
    parallel = compile_pomdp(koenig96, {g.name: LengthBounds(2, 14) for g in koenig96.groups})
    assert parallel.n_states == 7712 and sizes[2, 14] == 4 * (nodes + 21 * 13) < parallel.n_states / 6


def test_an_unknown_corridor_model_is_refused():
    with pytest.raises(ValueError, match="unknown corridor model 'spiral'"):
        compile_pomdp(tiny_map((2,)), {"c0": LengthBounds(2, 3)}, corridor_model="spiral")


@pytest.mark.parametrize("bounds", [LengthBounds(1, 3, True), LengthBounds(2, 3, False)])
def test_forward_backward_equals_brute_force(bounds, rng):
    pomdp = compile_pomdp(tiny_map((2,)), {"c0": bounds}, q=0.3, corridor_model="linear")
    params = random_params(pomdp, rng)
    steps = 3
    trace = Trace("t", rng.integers(0, 3, steps), rng.integers(-1, 5, (steps, 3)))
    initial = rng.dirichlet(np.ones(pomdp.n_states))
    total, marg = brute_force(pomdp, params, trace, initial)
    post = smooth(pomdp, params, trace, initial)
    assert post.log_likelihood == pytest.approx(np.log(total), rel=1e-10)
    np.testing.assert_allclose(post.smoothed, marg, atol=1e-10)


def test_hand_worked_counts_both_ways():
    """Two tied 3 m corridors A-B-C, driven end to end: westwards the robot enters each chain
    on p(3), eastwards it goes on at 1 m and leaves at 2 m; either way two counts of 3 m."""
    pomdp = compile_pomdp(tied_map(), {"c1=c2": LengthBounds(2, 4, open_ended=False)}, corridor_model="linear")
    params = ModelParams({"c1=c2": np.full(3, 1 / 3)}, perfect_sensor(), EXACT)
    for start, heading, door_side in (("C", Heading.W, 2), ("A", Heading.E, 1)):
        reports = np.full((6, 3), Report.NOTHING)
        reports[2, door_side] = Report.SMALL  # the door at B, north
        reports[-1, 0] = Report.WALL
        initial = np.zeros(pomdp.n_states)
        initial[node_state(pomdp, start, heading)] = 1.0
        trace = Trace(f"from {start}", [Action.FORWARD] * 6, reports)
        stats = expected_counts(pomdp, params, [trace], initial)
        np.testing.assert_allclose(stats.lengths, [0, 2, 0], atol=1e-9)
        new = m_step(pomdp, stats, Priors(lengths={"c1=c2": np.ones(3)}), params)
        np.testing.assert_allclose(new.lengths["c1=c2"], [0.2, 0.6, 0.2])


def test_sampling_and_the_default_stay_parallel(koenig96, koenig96_truth):
    pomdp, _ = true_model(koenig96, koenig96_truth)
    assert pomdp.corridor_model == "parallel"
    assert LearnSettings().corridor_model == "parallel"


@pytest.mark.filterwarnings("error:EM objective dropped:RuntimeWarning")
def test_both_models_learn_a_small_building(rng):
    """Two corridors at a corner, each traversed six times: both corridor models find both
    lengths (on 59 of 60 seeds each), the linear one with fewer states."""
    topomap = two_corridor_map()
    truth = {"c1": 6, "c2": 4}
    exact = {"parallel": 0, "linear": 0}
    for _ in range(4):
        traces = [s.trace for s in sample_traces(topomap, truth, rng, n_traces=2, coverage=6)]
        states = {}
        for model in exact:
            result = learn(topomap, traces, LearnSettings(corridor_model=model))
            assert result.pomdp.corridor_model == model
            learned = {
                g.name: result.pomdp.bounds[g.name].lmin + int(np.argmax(result.params.lengths[g.name]))
                for g in topomap.groups
            }
            exact[model] += learned == truth
            states[model] = result.pomdp.n_states
        assert states["linear"] < states["parallel"]
    assert exact["parallel"] >= 3 and exact["linear"] >= 3, exact


def test_with_priors_em_never_lowers_the_posterior_objective(rng):
    """The hazards' M-step is the exact MAP under the Dirichlet prior: the objective the
    monitor watches (log-likelihood plus log-prior) never drops."""
    import warnings

    from pipeline.learn.baum_welch import baum_welch
    from pipeline.learn.ranges import initial_params, make_priors

    topomap = two_corridor_map()
    truth = {"c1": 6, "c2": 4}
    traces = [s.trace for s in sample_traces(topomap, truth, rng, n_traces=2, coverage=3)]
    bounds = {g.name: LengthBounds(2, 9) for g in topomap.groups}
    pomdp = compile_pomdp(topomap, bounds, corridor_model="linear")
    priors = make_priors(topomap, bounds, LearnSettings(length_prior=3.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = baum_welch(pomdp, initial_params(topomap, bounds), traces, priors, max_iter=15, tol=0.0)
    assert (np.diff(fit.history) >= -1e-9).all()
