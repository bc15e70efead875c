"""Forward-backward against brute-force enumeration of every state path on tiny models."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import ModelError
from pipeline.learn.inference import (
    combo_classes,
    forward_filter,
    observation_table,
    smooth,
)
from pipeline.model.params import (
    Action,
    LengthBounds,
    ModelParams,
    factory_sensor_model,
)
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.traces import NO_READING, Trace
from tests.helpers import brute_force, dense, random_params, tiny_map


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
