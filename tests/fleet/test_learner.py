"""The fleet learns by `learn`'s rules: GROW-BW's rounds and EM loop are shared, so a
night grows early, raises floors and counts the steps it leaves out."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.fleet.health import health_rows
from pipeline.fleet.learner import FleetProblem, FleetStats, learn_night
from pipeline.fleet.state import FleetParams, FleetPriors, FleetState
from pipeline.fleet.tasks import LocalRunner
from pipeline.fleet.versions import version_tables
from pipeline.learn.estep import EStepPlan
from pipeline.learn.grow_bw import LearnSettings, learn
from pipeline.model.params import (
    Action,
    LengthBounds,
    ModelParams,
    factory_actuator_model,
)
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.traces import NO_READING, Trace
from pipeline.sim.sampling import sample_traces
from tests.helpers import EXACT, perfect_sensor, random_params, tiny_map


@pytest.fixture(scope="module")
def traces(koenig96, koenig96_truth) -> list[Trace]:
    return [s.trace for s in sample_traces(koenig96, koenig96_truth, np.random.default_rng(5), coverage=1)]


def test_a_fleet_of_one_robot_learns_what_learn_learns(koenig96, traces):
    """Without length pseudo-counts (the one thing a night carries over differently) one
    robot's first night is `learn` on its traces, round for round: the same early stops,
    the same floors raised, the same model."""
    settings = LearnSettings(workers=1, length_prior=0.0)
    alone = learn(koenig96, traces, settings)
    night = learn_night(koenig96, {"r1": traces}, None, settings)
    fields = ("bounds", "states", "iterations", "log_likelihood", "grown", "raised", "dropped")
    assert [[getattr(r, f) for f in fields] for r in night.rounds] == [[getattr(r, f) for f in fields] for r in alone.rounds]
    for group, pmf in alone.params.lengths.items():
        np.testing.assert_allclose(night.state.params.lengths[group], pmf, rtol=1e-12)
    np.testing.assert_allclose(night.state.params.sensor["r1"], alone.params.sensor, rtol=1e-12)
    assert dict(night.state.bounds) == dict(alone.pomdp.bounds)
    # the rules that were missing from the fleet's own loop are exercised here
    assert any(r.raised for r in night.rounds), "no floor was raised"
    assert any(r.grown and r.iterations < settings.iterations for r in night.rounds[:-1])


def test_early_growth_saves_iterations_and_floors_shrink_the_model(koenig96, traces):
    eager = learn_night(koenig96, {"r1": traces}, None, LearnSettings(workers=1))
    patient = learn_night(koenig96, {"r1": traces}, None, LearnSettings(workers=1, early_growth=False, prune_mass=0.0))
    assert sum(r.iterations for r in eager.rounds) < sum(r.iterations for r in patient.rounds)
    assert eager.pomdp.n_states < patient.pomdp.n_states
    assert not any(r.raised for r in patient.rounds)


def test_unexplained_steps_are_left_out_and_counted():
    """A robot whose models say it moves exactly drives past the end of a hallway of at
    most 4 m: the steps no state explains are left out of its night and counted."""
    topomap = tiny_map((3,), openings=False)
    bounds = {"c0": LengthBounds(2, 4, open_ended=False)}
    lengths = {"c0": np.full(3, 1 / 3)}
    state = FleetState(
        bounds,
        FleetParams(lengths, {"r1": perfect_sensor()}, {"r1": EXACT}),
        FleetPriors({"c0": np.zeros(3)}, {"r1": np.zeros_like(perfect_sensor())}, {"r1": np.zeros_like(EXACT)}),
        q=0.5,
    )
    room = Trace("room", [Action.FORWARD] * 12, np.full((12, 3), NO_READING))
    night = learn_night(topomap, {"r1": [room]}, state, LearnSettings(workers=1))
    assert night.dropped >= 1 and night.steps + night.dropped == 12
    assert night.rounds[-1].dropped == night.dropped == night.counts["r1"].dropped
    assert np.isfinite(night.rounds[-1].log_likelihood)
    health = health_rows("s", 1, "n1", night.counts, state)
    site_model = night.state.params.site_model(["r1"])
    table = version_tables("s", 1, "n1", night, site_model, health, LearnSettings())["fleet_health"]
    assert table.column("unexplained_steps").to_pylist() == [night.dropped]
    assert table.column("steps").to_pylist() == [night.steps]


def test_the_fleet_problem_pools_lengths_and_keeps_each_robots_models(rng):
    """E-step per robot; M-step: the site's lengths from both robots' counts pooled, each
    robot's models from its own counts (the same as learning it alone with those lengths)."""
    topomap = tiny_map((2,))
    pomdp = compile_pomdp(topomap, {"c0": LengthBounds(1, 3)}, q=0.3)
    one, two = random_params(pomdp, rng), random_params(pomdp, rng)
    params = FleetParams(one.lengths, {"a": one.sensor, "b": two.sensor}, {"a": one.actuator, "b": two.actuator})
    traces = {r: [Trace(f"{r}{k}", rng.integers(0, 3, 20), rng.integers(-1, 5, (20, 3))) for k in range(2)] for r in "ab"}
    priors = FleetPriors({"c0": np.ones(3)}, {r: np.ones((3, 3, 5)) for r in "ab"}, {r: np.ones((3, 4)) for r in "ab"})
    problem = FleetProblem(pomdp, traces, priors, LocalRunner(), EStepPlan())
    stats = problem.e_step(params)
    assert isinstance(stats, FleetStats) and set(stats.by_robot) == {"a", "b"}
    np.testing.assert_allclose(stats.lengths, stats.by_robot["a"].lengths + stats.by_robot["b"].lengths)
    new = problem.m_step(stats, params)
    pooled = stats.lengths + priors.lengths["c0"]
    np.testing.assert_allclose(new.lengths["c0"], pooled / pooled.sum())
    own = stats.by_robot["b"].actuator + priors.actuator["b"]
    np.testing.assert_allclose(new.actuator["b"], own / own.sum(axis=1, keepdims=True))
    assert not np.allclose(new.sensor["a"], new.sensor["b"])
    # EM never lowers the objective it reports
    assert problem.objective(problem.e_step(new), new) >= problem.objective(stats, params) - 1e-9


def test_a_night_without_steps_changes_nothing(koenig96):
    settings = LearnSettings(workers=1)
    first = learn_night(koenig96, {"r1": [Trace("empty", np.zeros(0, dtype=np.int8), np.zeros((0, 3), dtype=np.int8))]},
                        None, settings)
    assert first.steps == 0 and first.dropped == 0 and not first.counts
    start = first.state.params
    assert start.actuator["r1"] == pytest.approx(factory_actuator_model())
    assert isinstance(start.for_robot("r1"), ModelParams)


def test_a_versions_check_finds_the_same_on_one_thread_as_on_two(koenig96, traces):
    """The nightly runs a version's check as a one-thread task on a worker, or on the
    driver's threads: the same edits scored, to the same bits, and the same findings."""
    from pipeline.check.edits import RemoveOpening, edited_map
    from pipeline.fleet.versions import version_check

    node, side = next((n, h) for n, spec in koenig96.nodes.items() for h in sorted(spec.openings))
    broken = edited_map(koenig96, [RemoveOpening(node, side)])  # a door left off the map
    settings = LearnSettings(workers=2)
    night = learn_night(broken, {"r1": traces}, None, settings)
    one = version_check(night, traces, replace(settings, workers=1))
    two = version_check(night, traces, settings)
    assert one.candidates, "no edit was scored"
    assert [(f.kind, f.place, f.heading, f.evidence_bits) for f in one.candidates] == [
        (f.kind, f.place, f.heading, f.evidence_bits) for f in two.candidates
    ]
    assert one.findings == two.findings and one.mismatch_bits == two.mismatch_bits
