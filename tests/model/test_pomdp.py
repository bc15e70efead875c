"""The POMDP compiler: chains, shared ends, turns, walls, the open-ended chain, sizes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.model.params import (
    Action,
    LengthBounds,
    ModelParams,
    Outcome,
    SensorClass,
    factory_actuator_model,
)
from pipeline.model.pomdp import CORRIDOR_MODELS, compile_pomdp
from pipeline.model.topomap import Heading
from tests.helpers import (
    arrival_steps,
    expected_linear_size,
    expected_size,
    node_state,
    params_for,
    successors,
    tiny_map,
)


def test_exactly_l_forward_actions_cross_chain_l_both_ways():
    topomap = tiny_map((5,))
    pomdp = compile_pomdp(topomap, {"c0": LengthBounds(2, 6, open_ended=False)})
    values = pomdp.transition_values(params_for(pomdp))
    for start, end, heading in (("J0", "J1", Heading.E), ("J1", "J0", Heading.W)):
        first = successors(pomdp, values, node_state(pomdp, start, heading), Action.FORWARD)
        assert len(first) == 5  # one branch per chain, each with probability 1/5
        assert all(v == pytest.approx(0.2) for v in first.values())
        arrivals = {}
        for state in first:
            steps = 1
            while pomdp.locations.node[state // 4] < 0:
                (state,) = successors(pomdp, values, state, Action.FORWARD)
                steps += 1
            arrivals[steps] = state
        assert sorted(arrivals) == [2, 3, 4, 5, 6]
        assert set(arrivals.values()) == {node_state(pomdp, end, heading)}  # shared end state
        assert pomdp.describe_state(node_state(pomdp, end, heading)) == f"{end} facing {heading.name}"
        at = (lambda n: 1) if heading == Heading.E else (lambda n: n - 1)  # metres from c0's start, J0
        assert {pomdp.describe_state(s) for s in first} == {f"c0 (chain {n}) at {at(n)} m facing {heading.name}" for n in range(2, 7)}


def test_turning_around_inside_a_chain_stays_on_it():
    pomdp = compile_pomdp(tiny_map((5,)), {"c0": LengthBounds(3, 5, open_ended=False)})
    values = pomdp.transition_values(params_for(pomdp))
    cells = np.flatnonzero(pomdp.locations.corridor >= 0)
    for loc in cells:
        state = 4 * int(loc) + Heading.E
        for _ in range(2):
            (state,) = successors(pomdp, values, state, Action.TURN_LEFT)
        assert state == 4 * int(loc) + Heading.W


def test_turns_everywhere_forward_not_into_walls():
    topomap = tiny_map((3, 2))
    pomdp = compile_pomdp(topomap, {"c0": LengthBounds(2, 4), "c1": LengthBounds(1, 3)})
    rows = np.diff(pomdp.transitions.row_ptr).reshape(3, -1)
    assert (rows[Action.TURN_LEFT] == 4).all() and (rows[Action.TURN_RIGHT] == 4).all()
    for state in range(pomdp.n_states):
        loc, heading = state // 4, Heading(int(pomdp.heading[state]))
        facing = pomdp.locations.side_class[loc, heading]
        assert (rows[Action.FORWARD, state] > 0) == (facing == SensorClass.CORRIDOR)
    # the door at J0 is seen by the sensors but cannot be driven into
    assert pomdp.locations.side_class[0, Heading.N] == SensorClass.DOOR
    assert rows[Action.FORWARD, node_state(pomdp, "J0", Heading.N)] == 0


def test_unintended_orientations_follow_the_actuator_model():
    pomdp = compile_pomdp(tiny_map((3,)), {"c0": LengthBounds(3, 3, open_ended=False)})
    values = pomdp.transition_values(params_for(pomdp, actuator=factory_actuator_model()))
    start = node_state(pomdp, "J0", Heading.N)
    outcome = successors(pomdp, values, start, Action.TURN_RIGHT)
    act = factory_actuator_model()[Action.TURN_RIGHT]
    for o in Outcome:
        assert outcome[node_state(pomdp, "J0", Heading.N.turned(int(o)))] == pytest.approx(act[o])


@pytest.mark.parametrize("q", [0.05, 0.5])
def test_open_ended_chain_gives_the_geometric_tail(q):
    """p(l) = (1 - sum_{l' < lmax} p(l')) (1 - Q) Q^(l - lmax) for l >= lmax (paper, section 5)."""
    bounds = LengthBounds(2, 5, open_ended=True)
    pomdp = compile_pomdp(tiny_map((4,)), {"c0": bounds}, q=q)
    pmf = np.array([0.1, 0.2, 0.3, 0.4])
    values = pomdp.transition_values(params_for(pomdp, lengths={"c0": pmf}))
    # distribution of the number of forward steps from J0 to J1 (exact actions)
    arrived = arrival_steps(pomdp, values, node_state(pomdp, "J0", Heading.E))
    for length in range(2, 5):
        assert arrived[length] == pytest.approx(pmf[length - 2])
    for length in range(5, 30):
        assert arrived[length] == pytest.approx(pmf[-1] * (1 - q) * q ** (length - 5))






EXPECTED_SIZE = {"parallel": expected_size, "linear": expected_linear_size}


def test_sizes_of_the_paper_experiment(koenig96):
    """21 corridors, lmin = 2, lmax = 14: the paper reports 6672 states, 80346 transitions."""
    bounds = {g.name: LengthBounds(2, 14) for g in koenig96.groups}
    pomdp = compile_pomdp(koenig96, bounds)
    assert (pomdp.n_states, pomdp.n_transitions) == expected_size(koenig96, bounds)
    assert (pomdp.n_states, pomdp.n_transitions) == (7712, 79336)


@settings(max_examples=60, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 5), min_size=1, max_size=3),
    extra=st.integers(0, 3),
    open_ended=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
    model=st.sampled_from(CORRIDOR_MODELS),
    concentration=st.sampled_from([1.0, 0.1]),  # 0.1: lengths of (nearly) no mass
)
def test_every_defined_row_is_a_distribution(lengths, extra, open_ended, seed, model, concentration):
    rng = np.random.default_rng(seed)
    topomap = tiny_map(tuple(lengths))
    bounds = {}
    for i, lmin in enumerate(lengths):
        lmax = max(lmin + extra, 2 if open_ended else lmin)
        bounds[f"c{i}"] = LengthBounds(lmin, lmax, open_ended)
    pomdp = compile_pomdp(topomap, bounds, q=float(rng.uniform(0.01, 0.99)), corridor_model=model)
    params = ModelParams(
        {g: rng.dirichlet(np.ones(b.n_chains) * concentration) for g, b in bounds.items()},
        rng.dirichlet(np.ones(5), size=(3, 3)),
        rng.dirichlet(np.ones(4), size=3),
    )
    values = pomdp.transition_values(params)
    assert (values >= 0).all()
    sums = np.add.reduceat(values, pomdp.transitions.row_ptr[:-1]) if len(values) else []
    defined = np.diff(pomdp.transitions.row_ptr) > 0
    np.testing.assert_allclose(np.asarray(sums)[defined], 1.0, rtol=1e-12)
    assert (pomdp.transitions.dst < pomdp.n_states).all()
    assert EXPECTED_SIZE[model](topomap, bounds) == (pomdp.n_states, pomdp.n_transitions)


@settings(max_examples=40, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 6), min_size=1, max_size=4),
    extra=st.integers(0, 5),
    open_ended=st.booleans(),
    model=st.sampled_from(CORRIDOR_MODELS),
)
def test_the_size_estimate_is_the_compiled_size(lengths, extra, open_ended, model):
    """`estimate_pomdp_size` counts what `compile_pomdp` builds, without building it."""
    from pipeline.model.pomdp import estimate_pomdp_size

    topomap = tiny_map(tuple(lengths))
    bounds = {f"c{i}": LengthBounds(lmin, max(lmin + extra, 2 if open_ended else lmin), open_ended) for i, lmin in enumerate(lengths)}
    pomdp = compile_pomdp(topomap, bounds, corridor_model=model)
    size = estimate_pomdp_size(topomap, bounds, model)
    assert (size.n_states, size.n_transitions) == (pomdp.n_states, pomdp.n_transitions)


def test_a_model_too_big_for_the_budget_is_refused_with_its_figures(koenig96):
    from pipeline.errors import ModelError
    from pipeline.model.pomdp import estimate_pomdp_size, require_fits

    size = estimate_pomdp_size(koenig96, {g.name: LengthBounds(2, 14) for g in koenig96.groups})
    require_fits(size, 2048)
    with pytest.raises(ModelError, match=r"map\.yaml: its model would have 7,712 states and 79,336 transitions; compiling it needs about 12 MiB, more than --memory-mb 10"):
        require_fits(size, 10, "map.yaml")
