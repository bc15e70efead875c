"""Forward-backward against brute-force enumeration of every state path on tiny models."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.errors import ModelError
from pipeline.learn.inference import combo_classes, forward_filter, observation_table, smooth
from pipeline.model.params import Action, LengthBounds, ModelParams, factory_sensor_model
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.traces import NO_READING, Trace
from tests.conftest import tiny_map


def dense(pomdp, params):
    """Dense T[a], shape (A, S, S)."""
    s = pomdp.n_states
    values = pomdp.transition_values(params)
    t = pomdp.transitions
    out = np.zeros((3, s, s))
    np.add.at(out, (t.action(s), t.src(s), t.dst.astype(np.int64)), values)
    return out


def brute_force(pomdp, params, trace, initial):
    """Likelihood and state marginals by summing over every path s_-1, s_0, ..., s_T-1."""
    T = dense(pomdp, params)
    lik = observation_table(params.sensor, combo_classes(), trace.reports)[:, pomdp.combo]
    n, steps = pomdp.n_states, len(trace)
    total = 0.0
    marg = np.zeros((steps, n))
    for path in itertools.product(range(n), repeat=steps + 1):
        p = initial[path[0]]
        for t in range(steps):
            p *= T[trace.actions[t], path[t], path[t + 1]] * lik[t, path[t + 1]]
            if p == 0.0:
                break
        if p:
            total += p
            for t in range(steps):
                marg[t, path[t + 1]] += p
    return total, marg / total


def random_params(pomdp, rng):
    lengths = {g: rng.dirichlet(np.ones(b.n_chains)) for g, b in pomdp.bounds.items()}
    return ModelParams(
        lengths=lengths,
        sensor=rng.dirichlet(np.ones(5), size=(3, 3)),
        actuator=rng.dirichlet(np.ones(4), size=3),
    )


@pytest.mark.parametrize("bounds", [LengthBounds(1, 2, True), LengthBounds(2, 3, False)])
def test_forward_backward_equals_brute_force(bounds, rng):
    topomap = tiny_map((2,))
    pomdp = compile_pomdp(topomap, {"c0": bounds}, q=0.3)
    params = random_params(pomdp, rng)
    steps = 3
    trace = Trace(
        "t",
        rng.integers(0, 3, steps),
        rng.integers(-1, 5, (steps, 3)),
    )
    initial = rng.dirichlet(np.ones(pomdp.n_states))
    total, marg = brute_force(pomdp, params, trace, initial)
    post = smooth(pomdp, params, trace, initial)
    assert post.log_likelihood == pytest.approx(np.log(total), rel=1e-10)
    np.testing.assert_allclose(post.smoothed, marg, atol=1e-10)
    # the filter at the last step equals the smoother there
    np.testing.assert_allclose(post.filtered[-1], post.smoothed[-1], atol=1e-12)


def test_filter_matches_dense_recursion(rng):
    topomap = tiny_map((3, 2))
    pomdp = compile_pomdp(
        topomap, {"c0": LengthBounds(2, 4), "c1": LengthBounds(1, 3)}, q=0.1
    )
    params = random_params(pomdp, rng)
    trace = Trace("t", rng.integers(0, 3, 25), rng.integers(0, 5, (25, 3)))
    T = dense(pomdp, params)
    lik = observation_table(params.sensor, combo_classes(), trace.reports)[:, pomdp.combo]
    belief = pomdp.uniform_belief()
    loglik = 0.0
    filtered = []
    for t in range(len(trace)):
        belief = belief @ T[trace.actions[t]] * lik[t]
        loglik += np.log(belief.sum())
        belief /= belief.sum()
        filtered.append(belief)
    alpha, ll = forward_filter(pomdp, params, trace)
    np.testing.assert_allclose(alpha, np.array(filtered), atol=1e-12)
    assert ll == pytest.approx(loglik, rel=1e-12)


def test_impossible_trace_names_its_step():
    topomap = tiny_map((2,), openings=False)
    pomdp = compile_pomdp(topomap, {"c0": LengthBounds(2, 2, open_ended=False)})
    exact = np.array([[1.0, 0, 0, 0], [0, 0, 0, 1.0], [0, 1.0, 0, 0]])
    params = ModelParams({"c0": np.ones(1)}, factory_sensor_model(), exact)
    # with exact actions, three forward moves cannot happen in a 2 m dead-end hallway
    actions = [Action.FORWARD] * 3
    trace = Trace("hallway", actions, np.full((3, 3), NO_READING))
    with pytest.raises(ModelError, match=r"trace hallway: step 2 \(forward\) cannot be explained"):
        forward_filter(pomdp, params, trace)
