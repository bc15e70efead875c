"""GROW-BW: initial bounds, the growth rule, warm starts, hard bounds, the learning loop."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.learn.grow_bw import GrowSettings, LearnSettings, learn
from pipeline.learn.ranges import fixed_bounds, grow_bounds, initial_bounds, raise_floors, regrid_lengths
from pipeline.learn.inference import log_likelihood
from pipeline.model.params import LengthBounds
from pipeline.model.topomap import parse_map
from pipeline.sim.sampling import sample_traces
from tests.helpers import two_corridor_map

PAPER = GrowSettings(x=0, y=0, z=1, p=0.05, q=0.05)




def test_paper_parameters_start_at_three_and_grow_by_two():
    topomap = two_corridor_map()
    settings = LearnSettings(grow=PAPER)
    bounds = initial_bounds(topomap, settings)
    assert bounds["c1"] == LengthBounds(2, 3, open_ended=True)
    lengths = {"c1": np.array([0.5, 0.5]), "c2": np.array([0.97, 0.03])}
    grown, which = grow_bounds(topomap, bounds, lengths, settings)
    assert which == ("c1",)
    assert grown["c1"] == LengthBounds(2, 5, open_ended=True)
    assert grown["c2"] == bounds["c2"]


def test_y_widens_the_top_that_is_tested():
    topomap = two_corridor_map()
    settings = LearnSettings(grow=GrowSettings(y=1, p=0.05))
    bounds = {"c1": LengthBounds(2, 6), "c2": LengthBounds(2, 6)}
    lengths = {"c1": np.array([0.9, 0.0, 0.0, 0.06, 0.04]), "c2": np.array([0.96, 0, 0, 0, 0.04])}
    _, which = grow_bounds(topomap, bounds, lengths, settings)
    assert which == ("c1",)  # 0.06 + 0.04 at lengths 5 and 6+


def test_growth_stops_at_the_cap_and_at_a_hard_bound():
    topomap = two_corridor_map(max_m=6)
    settings = LearnSettings(max_m=8, grow=PAPER)
    bounds = {"c1": LengthBounds(2, 5), "c2": LengthBounds(2, 7)}
    top = {"c1": np.array([0, 0, 0, 1.0]), "c2": np.array([0, 0, 0, 0, 0, 1.0])}
    grown, _ = grow_bounds(topomap, bounds, top, settings)
    assert grown["c1"] == LengthBounds(2, 6, open_ended=False)  # the map's max_m is hard
    assert grown["c2"] == LengthBounds(2, 8, open_ended=True)  # the cap is not
    again, which = grow_bounds(topomap, grown, {"c1": np.ones(5) / 5, "c2": np.eye(7)[6]}, settings)
    assert which == () and again == grown


def test_bw_uses_fixed_bounds_and_the_map_s_own():
    topomap = two_corridor_map(min_m=4)
    bounds = fixed_bounds(topomap, LearnSettings(algorithm="bw"))
    assert bounds == {"c1": LengthBounds(4, 14), "c2": LengthBounds(2, 14)}


def test_a_sketch_starts_the_range_above_it():
    topomap = two_corridor_map(sketch_m=9)
    assert initial_bounds(topomap, LearnSettings())["c1"] == LengthBounds(2, 11)


def test_regrid_keeps_known_lengths_and_spreads_the_open_chain():
    old, new = LengthBounds(2, 4), LengthBounds(2, 6)
    pmf = regrid_lengths(np.array([0.2, 0.2, 0.6]), old, new)
    assert pmf.sum() == pytest.approx(1.0)
    assert pmf[0] == pytest.approx(0.99 * 0.2 + 0.01 / 5)
    np.testing.assert_allclose(pmf[2:], 0.99 * 0.2 + 0.01 / 5)  # 0.6 over lengths 4, 5, 6+


def test_learns_a_small_building(rng):
    """A T of three corridors, each traversed four times: nearly every seed is learned exactly
    (dead ends entered and left again are the weak spot: a missed wall ahead leaves the
    depth unseen), and GROW-BW's final model is smaller than plain Baum-Welch's."""
    text = {
        "name": "tee",
        "nodes": {"A": {}, "B": {"openings": ["S"]}, "C": {}, "E": {}},
        "corridors": {
            "ab": {"from": "A", "to": "B", "heading": "E"},
            "be": {"from": "B", "to": "E", "heading": "E"},
            "bc": {"from": "B", "to": "C", "heading": "N"},
        },
    }
    topomap = parse_map(text)
    truth = {"ab": 7, "be": 3, "bc": 5}
    exact = {"grow-bw": 0, "bw": 0}
    for _ in range(6):
        traces = [s.trace for s in sample_traces(topomap, truth, rng, n_traces=2, coverage=4)]
        results = {a: learn(topomap, traces, LearnSettings(algorithm=a)) for a in exact}
        for algorithm, result in results.items():
            learned = {
                g.name: result.pomdp.bounds[g.name].lmin + int(np.argmax(result.params.lengths[g.name]))
                for g in topomap.groups
            }
            exact[algorithm] += learned == truth
        grow = results["grow-bw"]
        assert len(grow.rounds) > 1 and grow.pomdp.n_states < results["bw"].pomdp.n_states
        assert [r.bounds["ab"].lmax for r in grow.rounds][:3] == [3, 5, 7]
    assert exact["grow-bw"] >= 5 and exact["bw"] >= 5, exact


def test_a_sketch_beats_the_drawing_and_the_drawing_can_be_ignored():
    topomap = parse_map(
        {
            "name": "drawn",
            "nodes": {"A": {"xy": [0, 0]}, "B": {"xy": [12, 0]}, "C": {"xy": [12, 5]}},
            "corridors": {
                "ab": {"from": "A", "to": "B", "heading": "E"},
                "bc": {"from": "B", "to": "C", "heading": "N", "sketch_m": 8},
            },
        }
    )
    settings = LearnSettings()
    assert initial_bounds(topomap, settings)["ab"] == LengthBounds(2, 14)
    assert initial_bounds(topomap, settings)["bc"] == LengthBounds(2, 10)
    blind = initial_bounds(topomap, LearnSettings(use_xy=False))
    assert blind["ab"] == LengthBounds(2, 3) and blind["bc"] == LengthBounds(2, 10)


def test_floors_rise_above_lengths_the_traces_never_took():
    topomap = two_corridor_map()
    settings = LearnSettings(prune_mass=1e-3)
    bounds = {"c1": LengthBounds(2, 9), "c2": LengthBounds(2, 5)}
    counts = {"c1": np.array([0, 0, 1e-5, 0, 2.0, 3.0, 0.5, 0.1]), "c2": np.array([0.5, 1.0, 0.2, 0.1])}
    raised, which = raise_floors(topomap, bounds, counts, settings)
    assert which == ("c1",) and raised["c1"] == LengthBounds(6, 9)  # 1e-5 of 5.6 below 6; mode 7
    assert raised["c2"] == bounds["c2"]
    assert raise_floors(topomap, bounds, counts, LearnSettings(prune_mass=0))[1] == ()


def test_out_of_rounds_the_model_still_fits_its_bounds(rng):
    """The last allowed round wants to grow: a warning, and the model as fitted, not one
    whose length distributions were already stretched to bounds it was never compiled on."""
    topomap = two_corridor_map()
    traces = [s.trace for s in sample_traces(topomap, {"c1": 7, "c2": 4}, rng, n_traces=1, coverage=2)]
    settings = LearnSettings(grow=GrowSettings(max_rounds=1), use_xy=False)
    with pytest.warns(UserWarning, match="stopped after 1 rounds"):
        result = learn(topomap, traces, settings)
    assert result.rounds[-1].grown
    for g, pmf in result.params.lengths.items():
        assert len(pmf) == result.pomdp.bounds[g].n_chains == result.rounds[-1].bounds[g].n_chains
    assert np.isfinite(sum(log_likelihood(result.pomdp, result.params, t) for t in traces))
