"""A map's symmetries: turns and mirror images of the compass that map it onto itself."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.model.params import LengthBounds, ModelParams, factory_actuator_model, factory_sensor_model
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.symmetry import COMPASS_MAPS, group_symmetries
from pipeline.model.topomap import Heading, load_map, map_to_spec, parse_map
from pipeline.results.learned import exact_length_probability, symmetric_probabilities
from pipeline.settings import LearnSettings
from tests.helpers import EXAMPLES, tiny_map

BOUNDS = lambda g: (g.min_m, g.max_m, g.sketch_m)  # noqa: E731


def _square(**changes):
    """examples/square as a spec, with `changes` (node or corridor -> its new entry)."""
    spec = map_to_spec(load_map(EXAMPLES / "square" / "map.yaml"))
    for name, entry in changes.items():
        spec["nodes" if name in spec["nodes"] else "corridors"][name] = entry
    return parse_map(spec, source="square.yaml")


def test_the_compass_maps_are_the_eight_turns_and_mirrors():
    assert len(set(COMPASS_MAPS)) == 8 and COMPASS_MAPS[0] == tuple(Heading)
    for m in COMPASS_MAPS:  # each keeps opposite sides opposite
        assert all(m[h.opposite] == m[h].opposite for h in Heading)


def test_a_square_with_a_door_on_each_side_looks_the_same_eight_ways():
    found = group_symmetries(load_map(EXAMPLES / "square" / "map.yaml"), BOUNDS)
    assert len(found) == 7
    rows, columns = {"n1=c1=s1", "n2=c2=s2"}, {"w1=m1=e1", "w2=m2=e2"}
    assert any(all(perm[g] in columns for g in rows) for perm in found)  # a quarter turn
    for perm in found:
        assert sorted(perm) == sorted(perm.values())  # permutations of the groups


def test_a_door_a_sketch_or_bounds_break_the_symmetry():
    no_north_door = _square(N={})
    (mirror,) = group_symmetries(no_north_door, BOUNDS)  # west and east doors swap
    assert mirror == {"n1=c1=s1": "n2=c2=s2", "n2=c2=s2": "n1=c1=s1", "w1=m1=e1": "w1=m1=e1", "w2=m2=e2": "w2=m2=e2"}
    one_sketch = _square(n1={"from": "NW", "to": "N", "heading": "E", "sketch_m": 17})
    assert len(group_symmetries(one_sketch, BOUNDS)) == 1  # only the north-south mirror keeps n1's group
    two = _square(n1={"from": "NW", "to": "N", "heading": "E", "sketch_m": 17},
                  w1={"from": "W", "to": "NW", "heading": "N", "max_m": 16})
    assert group_symmetries(two, BOUNDS) == []


def test_the_example_buildings_have_no_symmetry():
    for building in ("koenig96", "hallway", "hospital"):
        assert group_symmetries(load_map(EXAMPLES / building / "map.yaml"), BOUNDS) == []


@pytest.mark.parametrize(("doors", "expected"), [((), 1), (("J0",), 0), (("J0", "J2"), 1)])
def test_a_straight_hallway_is_its_own_mirror_image_unless_a_door_says_which_end(doors, expected):
    spec = map_to_spec(tiny_map((2, 2), openings=False))
    for node in doors:
        spec["nodes"][node] = {"openings": ["N"]}
    found = group_symmetries(parse_map(spec, source="hall.yaml"), BOUNDS)
    assert len(found) == expected
    if expected:
        assert found[0] == {"c0": "c1", "c1": "c0"}


def test_the_probability_of_a_length_on_a_symmetric_map_counts_the_twin_reading():
    """A hallway of two corridors learned as 3 m then 5 m: read end for end, the first is
    5 m; each reading is as likely, so 3 m for the first has probability about one half."""
    topomap = tiny_map((3, 5), openings=False)
    bounds = {"c0": LengthBounds(2, 6, False), "c1": LengthBounds(2, 6, False)}
    pomdp = compile_pomdp(topomap, bounds)
    first, second = np.full(5, 0.025), np.full(5, 0.025)
    first[1], second[3] = 0.9, 0.9
    params = ModelParams({"c0": first, "c1": second}, factory_sensor_model(), factory_actuator_model())
    honest = symmetric_probabilities(pomdp, params, LearnSettings(), {"c0": 3, "c1": 5})
    assert honest == pytest.approx({"c0": (0.9 + 0.025) / 2, "c1": (0.9 + 0.025) / 2})
    one_door = parse_map({**map_to_spec(topomap), "nodes": {"J0": {"openings": ["N"]}, "J1": {}, "J2": {}}}, source="h.yaml")
    plain = symmetric_probabilities(compile_pomdp(one_door, bounds), params, LearnSettings(), {"c0": 3, "c1": 5})
    assert plain == pytest.approx({"c0": 0.9, "c1": 0.9})  # a door tells the ends apart


@given(st.integers(1, 6), st.integers(0, 5), st.booleans(), st.floats(0.05, 0.9), st.integers(0, 2**31))
def test_exact_length_probabilities_sum_to_one(lmin, extra, open_ended, q, seed):
    bounds = LengthBounds(lmin, max(lmin + extra, 2 if open_ended else 1), open_ended)
    pmf = np.random.default_rng(seed).dirichlet(np.ones(bounds.n_chains))
    total = sum(exact_length_probability(pmf, bounds, q, length) for length in range(bounds.lmax + 400))
    assert total == pytest.approx(1.0, abs=1e-9)
