"""A map's symmetries: turns of the compass that map it onto itself."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.model.params import LengthBounds, ModelParams, factory_actuator_model, factory_sensor_model
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.symmetry import COMPASS_TURNS, group_symmetries
from pipeline.model.topomap import Heading, load_map, map_to_spec, parse_map
from pipeline.results.learned import exact_length_probability, prior_symmetries, symmetric_probabilities
from pipeline.settings import LearnSettings
from tests.helpers import EXAMPLES, tiny_map

BOUNDS = lambda g: (g.min_m, g.max_m, g.sketch_m)  # noqa: E731


def _square(**changes):
    """examples/square as a spec, with `changes` (node or corridor -> its new entry)."""
    spec = map_to_spec(load_map(EXAMPLES / "square" / "map.yaml"))
    for name, entry in changes.items():
        spec["nodes" if name in spec["nodes"] else "corridors"][name] = entry
    return parse_map(spec, source="square.yaml")


def test_the_compass_turns_keep_left_and_right():
    assert len(set(COMPASS_TURNS)) == 4 and COMPASS_TURNS[0] == tuple(Heading)
    for m in COMPASS_TURNS:  # a turn keeps what is left of what: no mirror images
        assert all(m[h.turned(1)] == m[h].turned(1) for h in Heading)


def test_a_square_with_a_door_on_each_side_looks_the_same_four_ways():
    found = group_symmetries(load_map(EXAMPLES / "square" / "map.yaml"), BOUNDS)
    assert len(found) == 3
    rows, columns = {"n1=c1=s1", "n2=c2=s2"}, {"w1=m1=e1", "w2=m2=e2"}
    assert any(all(perm[g] in columns for g in rows) for perm in found)  # a quarter turn
    for perm in found:
        assert sorted(perm) == sorted(perm.values())  # permutations of the groups


def test_a_door_or_a_sketch_breaks_the_symmetry_and_a_mirror_image_is_none():
    (half_turn,) = group_symmetries(_square(N={}, S={}), BOUNDS)  # doors W and E only
    assert half_turn == {"n1=c1=s1": "n2=c2=s2", "n2=c2=s2": "n1=c1=s1", "w1=m1=e1": "w2=m2=e2", "w2=m2=e2": "w1=m1=e1"}
    assert group_symmetries(_square(N={}), BOUNDS) == []  # the west-east mirror would keep it: not a twin
    assert group_symmetries(_square(n1={"from": "NW", "to": "N", "heading": "E", "sketch_m": 17}), BOUNDS) == []


def test_the_example_buildings_have_no_symmetry():
    for building in ("koenig96", "hallway", "hospital"):
        assert group_symmetries(load_map(EXAMPLES / building / "map.yaml"), BOUNDS) == []


@pytest.mark.parametrize(("doors", "expected"), [
    ((), 1), ((("J0", "N"),), 0), ((("J0", "N"), ("J2", "N")), 0), ((("J0", "N"), ("J2", "S")), 1),
])
def test_a_straight_hallway_is_its_own_twin_end_for_end_unless_a_door_says_which_end(doors, expected):
    spec = map_to_spec(tiny_map((2, 2), openings=False))
    for node, side in doors:
        spec["nodes"][node] = {"openings": [side]}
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
    honest = symmetric_probabilities(pomdp, params, prior_symmetries(topomap, LearnSettings()), {"c0": 3, "c1": 5})
    assert honest == pytest.approx({"c0": (0.9 + 0.025) / 2, "c1": (0.9 + 0.025) / 2})
    one_door = parse_map({**map_to_spec(topomap), "nodes": {"J0": {"openings": ["N"]}, "J1": {}, "J2": {}}}, source="h.yaml")
    plain = symmetric_probabilities(compile_pomdp(one_door, bounds), params, prior_symmetries(one_door, LearnSettings()), {"c0": 3, "c1": 5})
    assert plain == pytest.approx({"c0": 0.9, "c1": 0.9})  # a door tells the ends apart


@given(st.integers(1, 6), st.integers(0, 5), st.booleans(), st.floats(0.05, 0.9), st.integers(0, 2**31))
def test_exact_length_probabilities_sum_to_one(lmin, extra, open_ended, q, seed):
    bounds = LengthBounds(lmin, max(lmin + extra, 2 if open_ended else 1), open_ended)
    pmf = np.random.default_rng(seed).dirichlet(np.ones(bounds.n_chains))
    total = sum(exact_length_probability(pmf, bounds, q, length) for length in range(bounds.lmax + 400))
    assert total == pytest.approx(1.0, abs=1e-9)


def test_on_a_symmetric_map_the_interval_spans_the_twin_readings():
    """Read end for end, the 3 m corridor is the 5 m one: its 90 % interval must hold both."""
    from pipeline.results.fine_lengths import FineLength
    from pipeline.results.learned import corridors_table

    bounds = {"c0": LengthBounds(2, 6, False), "c1": LengthBounds(2, 6, False)}
    first, second = np.full(5, 0.025), np.full(5, 0.025)
    first[1], second[3] = 0.9, 0.9
    params = ModelParams({"c0": first, "c1": second}, factory_sensor_model(), factory_actuator_model())
    fine = {"c0": FineLength(3.1, 2.9, 3.3, 4), "c1": FineLength(5.2, 5.0, 5.4, 4)}
    hall = tiny_map((3, 5), openings=False)
    door = parse_map({**map_to_spec(hall), "nodes": {"J0": {"openings": ["N"]}, "J1": {}, "J2": {}}}, source="h.yaml")
    for topomap, expected in ((hall, (2.9, 5.4)), (door, (2.9, 3.3))):
        row = corridors_table(compile_pomdp(topomap, bounds), params, LearnSettings(), fine=fine).to_pylist()[0]
        assert (row["corridor"], row["length_m"], row["learned_length_m"]) == ("c0", 3.1, 3)
        assert (row["length_lo_m"], row["length_hi_m"]) == expected
