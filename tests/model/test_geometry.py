"""The map's loop constraints: derived from hand-made maps with known cycles, and from
generated grids whose true lengths must close every loop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pipeline.model.geometry import loop_constraints
from pipeline.model.topomap import load_map, parse_map
from pipeline.model.truth import load_truth
from pipeline.sim.buildings import grid_building
from tests.helpers import ACES, EXAMPLES


def build(corridors: dict[str, tuple[str, str, str]], groups: list[list[str]] | None = None):
    nodes = {n: {} for a, b, _ in corridors.values() for n in (a, b)}
    spec = {
        "name": "hand",
        "nodes": nodes,
        "corridors": {c: {"from": a, "to": b, "heading": h} for c, (a, b, h) in corridors.items()},
    }
    if groups:
        spec["equal_length"] = groups
    return parse_map(spec, source="hand.yaml")


RECTANGLE = {"s": ("A", "B", "E"), "e": ("B", "C", "N"), "n": ("C", "D", "W"), "w": ("D", "A", "S")}


def test_a_rectangle_s_opposite_sides_are_equal():
    lc = loop_constraints(build(RECTANGLE))
    assert lc.n_constraints == 2
    assert sorted(lc.axes) == ["x", "y"]
    assert lc.satisfied({"s": 7, "n": 7, "e": 3, "w": 3})
    assert not lc.satisfied({"s": 7, "n": 6, "e": 3, "w": 3})
    residual = dict(zip(lc.axes, np.abs(lc.residuals({"s": 7, "n": 6, "e": 3, "w": 5}))))
    assert residual == {"x": 1.0, "y": 2.0}


def test_a_group_that_already_ties_opposite_sides_leaves_only_the_other_axis():
    lc = loop_constraints(build(RECTANGLE, groups=[["s", "n"]]))
    assert lc.axes == ("y",)
    assert lc.satisfied({"s": 7, "e": 3, "w": 3}) and not lc.satisfied({"s": 7, "e": 3, "w": 4})


def test_a_grid_s_rows_add_up():
    # 3 x 2 junctions: two squares side by side, 7 corridors, 2 independent loops.
    grid = {
        "b1": ("A", "B", "E"), "b2": ("B", "C", "E"),
        "t1": ("D", "E", "E"), "t2": ("E", "F", "E"),
        "l": ("A", "D", "N"), "m": ("B", "E", "N"), "r": ("C", "F", "N"),
    }
    lc = loop_constraints(build(grid))
    assert lc.n_constraints == 4
    ok = {"b1": 4, "b2": 6, "t1": 4, "t2": 6, "l": 3, "m": 3, "r": 3}
    assert lc.satisfied(ok)
    # The outer loop (b1 + b2 = t1 + t2) holds, yet a row inside does not add up.
    assert not lc.satisfied({**ok, "t1": 5, "t2": 5})


def test_a_figure_eight_has_two_loops_and_a_tree_none():
    eight = {
        **RECTANGLE,
        "s2": ("C", "G", "E"), "e2": ("G", "H", "N"), "n2": ("H", "I", "W"), "w2": ("I", "C", "S"),
    }
    lc = loop_constraints(build(eight))
    assert lc.n_constraints == 4
    assert {frozenset(c) for c in lc.cycles} == {frozenset(RECTANGLE), frozenset({"s2", "e2", "n2", "w2"})}
    tree = {"a": ("A", "B", "E"), "b": ("B", "C", "N"), "c": ("B", "D", "E"), "d": ("D", "E", "S")}
    assert loop_constraints(build(tree)).n_constraints == 0


def test_nearest_closes_every_loop_and_keeps_bounds():
    lc = loop_constraints(build(RECTANGLE))
    # A strong belief in s = 7 and a weak one in n = 9: the loop closes at 7.
    near = lc.nearest({"s": 7, "n": 9, "e": 3, "w": 3}, weights={"s": 5.0, "n": 1.0})
    assert near == {"s": 7, "n": 7, "e": 3, "w": 3}
    near = lc.nearest({"s": 7, "n": 9, "e": 3, "w": 3}, bounds={"n": (8, 12)})
    assert near is not None and near["s"] == near["n"] >= 8
    assert lc.nearest({"s": 7, "n": 9, "e": 3, "w": 3}, bounds={"s": (1, 5), "n": (8, 12)}) is None


def test_a_loop_that_cannot_close_has_no_consistent_lengths():
    # Four corridors all heading clockwise east/north can never return to the start.
    spiral = {"a": ("A", "B", "E"), "b": ("B", "C", "N"), "c": ("C", "D", "E"), "d": ("A", "D", "N")}
    lc = loop_constraints(build(spiral))
    assert lc.nearest({"a": 3, "b": 3, "c": 3, "d": 3}) is None


@settings(max_examples=25, deadline=None)
@given(n=st.integers(4, 24), seed=st.integers(0, 2**31 - 1))
def test_true_lengths_of_generated_grids_close_every_loop(n, seed):
    try:
        building = grid_building(n, np.random.default_rng(seed), length_range_m=(3, 30))
    except ValueError:  # too few corridors to keep that grid connected
        assume(False)
    spec = {k: v for k, v in building.spec.items() if k != "equal_length"}
    topomap = parse_map(spec, source="<grid>")
    lc = loop_constraints(topomap)
    truth = {c: float(v) for c, v in building.truth.items()}
    assert lc.satisfied(truth)
    assert lc.n_constraints <= 2 * (len(topomap.corridors) - len(topomap.nodes) + 1)
    looped = [g for i, g in enumerate(lc.groups) if np.any(lc.matrix[:, i])]
    if looped:
        broken = dict(truth)
        broken[looped[0]] += 1
        assert not lc.satisfied(broken)
        assert lc.nearest(broken, weights={g: (0.1 if g == looped[0] else 1.0) for g in lc.groups}) == {
            g: int(v) for g, v in truth.items()
        }


@pytest.mark.parametrize("example", ["koenig96", "hallway", "hospital"])
def test_the_examples_truths_close_their_loops(example):
    topomap = load_map(EXAMPLES / example / "map.yaml")
    truth = load_truth(EXAMPLES / example / "truth.csv", topomap)
    lengths = {g.name: truth[g.corridors[0]] for g in topomap.groups}
    assert loop_constraints(topomap).satisfied(lengths)


@pytest.mark.skipif(not ACES.exists(), reason="the real ACES data is not beside the clone")
def test_the_aces_truth_closes_its_loops():
    topomap = load_map(ACES / "map.yaml")
    truth = load_truth(ACES / "truth.csv", topomap)
    lengths = {g.name: truth[g.corridors[0]] for g in topomap.groups}
    assert loop_constraints(topomap).satisfied(lengths)
