"""Using the learned model: belief tracking, the Viterbi route, pruning, `growbw localize`."""

from __future__ import annotations

import itertools

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pipeline.learn.inference import combo_classes, forward_filter, observation_table
from pipeline.learn.localize import BeliefTracker, decoded, filtered, prune_model
from pipeline.model.params import LengthBounds
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.traces import Trace
from pipeline.sim.sampling import sample_traces, true_model
from stages.cli import app
from tests.helpers import EXAMPLES, dense, random_params, tiny_map


def brute_force_route(pomdp, params, trace):
    """The most probable state sequence by trying every one (uniform start)."""
    T = dense(pomdp, params)
    lik = observation_table(params.sensor, combo_classes(), trace.reports)[:, pomdp.combo]
    n = pomdp.n_states
    best, best_path = -1.0, None
    for path in itertools.product(range(n), repeat=len(trace) + 1):
        p = 1.0 / n
        for t in range(len(trace)):
            p *= T[trace.actions[t], path[t], path[t + 1]] * lik[t, path[t + 1]]
            if p == 0.0:
                break
        if p > best:
            best, best_path = p, path[1:]
    return np.array(best_path)


def test_viterbi_equals_brute_force_on_a_tiny_model(rng):
    pomdp = compile_pomdp(tiny_map((2,)), {"c0": LengthBounds(1, 2, True)}, q=0.3)
    params = random_params(pomdp, rng)
    trace = Trace("t", rng.integers(0, 3, 4), rng.integers(0, 5, (4, 3)))
    np.testing.assert_array_equal(decoded(pomdp, params, trace), brute_force_route(pomdp, params, trace))


def test_the_route_and_the_belief_in_blocks_and_online(koenig96, koenig96_truth, rng):
    sampled = sample_traces(koenig96, koenig96_truth, rng, n_traces=1, coverage=2)[0]
    pomdp, params = true_model(koenig96, koenig96_truth)
    route = decoded(pomdp, params, sampled.trace, block=11)
    np.testing.assert_array_equal(route, decoded(pomdp, params, sampled.trace, block=10_000))
    assert (route == sampled.states).mean() > 0.9
    online = filtered(pomdp, params, sampled.trace)
    alpha, ll = forward_filter(pomdp, params, sampled.trace)
    from pipeline.learn.posteriors import PlaceIndex

    mass = np.asarray(alpha @ PlaceIndex(pomdp).onehot)
    np.testing.assert_array_equal(online["place"], mass.argmax(axis=1))
    np.testing.assert_allclose(online["probability"], mass.max(axis=1))
    assert np.nansum(online["log_likelihood"]) == pytest.approx(ll)
    tracker = BeliefTracker(pomdp, params)
    steps = [tracker.update(a, r) for a, r in zip(sampled.trace.actions[:50], sampled.trace.reports[:50])]
    assert [s.state for s in steps] == list(online["state"][:50])


def test_an_unexplained_step_restarts_the_route():
    from tests.helpers import EXACT, dead_end_trace

    pomdp, params, _, _ = dead_end_trace(5)
    params = type(params)(params.lengths, params.sensor, EXACT)
    trace = Trace("room", [0] * 9, np.full((9, 3), -1))
    route = decoded(pomdp, params, trace)
    assert (route < 0).any() and (route >= 0).any()
    assert (filtered(pomdp, params, trace)["place"] < 0).any()


def test_pruning_drops_negligible_chains(koenig96):
    bounds = {g.name: LengthBounds(2, 14) for g in koenig96.groups}
    pomdp = compile_pomdp(koenig96, bounds)
    lengths = {}
    for g in koenig96.groups:
        p = np.full(13, 1e-5)
        p[5:8] = [0.2, 0.6, 0.2]
        lengths[g.name] = p / p.sum()
    from pipeline.model.params import (
        ModelParams,
        factory_actuator_model,
        factory_sensor_model,
    )

    pruned, params = prune_model(pomdp, ModelParams(lengths, factory_sensor_model(), factory_actuator_model()), mass=1e-3)
    assert pruned.n_states < pomdp.n_states / 3
    for g, b in pruned.bounds.items():
        # the top was dropped, so the range closes: the kept lengths keep their odds
        assert (b.lmin, b.lmax, b.open_ended) == (7, 9, False)
        assert params.lengths[g] == pytest.approx([0.2, 0.6, 0.2], rel=1e-3)


def test_pruning_keeps_an_open_top_that_holds_mass(koenig96):
    bounds = {g.name: LengthBounds(2, 9) for g in koenig96.groups}
    pomdp = compile_pomdp(koenig96, bounds)
    p = np.array([1e-6, 1e-6, 1e-6, 1e-6, 0.3, 0.3, 0.2, 0.2 - 4e-6])
    from pipeline.model.params import (
        ModelParams,
        factory_actuator_model,
        factory_sensor_model,
    )

    pruned, params = prune_model(
        pomdp, ModelParams({g.name: p for g in koenig96.groups}, factory_sensor_model(), factory_actuator_model())
    )
    for g, b in pruned.bounds.items():
        assert (b.lmin, b.lmax, b.open_ended) == (6, 9, True)
        assert params.lengths[g] == pytest.approx(p[4:] / p[4:].sum())


def test_growbw_localize(tmp_path):
    map_path, truth = EXAMPLES / "koenig96" / "map.yaml", EXAMPLES / "koenig96" / "truth.csv"
    runner = CliRunner()
    assert runner.invoke(app, ["sample", "--map", str(map_path), "--truth", str(truth), "--out", str(tmp_path / "a.parquet"), "--seed", "4"]).exit_code == 0
    assert runner.invoke(app, ["sample", "--map", str(map_path), "--truth", str(truth), "--out", str(tmp_path / "b.parquet"), "--seed", "5"]).exit_code == 0
    assert runner.invoke(app, ["learn", str(tmp_path / "a.parquet"), "--map", str(map_path), "--out", str(tmp_path / "run")]).exit_code == 0
    r = runner.invoke(app, ["localize", str(tmp_path / "b.parquet"), "--model", str(tmp_path / "run")])
    assert r.exit_code == 0, r.output
    table = pq.read_table(tmp_path / "run" / "localize" / "b" / "localization.parquet").to_pylist()
    assert len(table) > 100 and "steps localised" in r.output
    assert {row["route_kind"] for row in table} <= {"node", "corridor"}
    assert (tmp_path / "run" / "localize" / "b" / "localization.svg").exists()
    bad = runner.invoke(app, ["localize", str(tmp_path / "b.parquet"), "--model", str(tmp_path)])
    assert bad.exit_code == 2 and "no model.json" in bad.output
