"""The building in continuous space: layout, loop rejection, walls, ray casting, locating."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from pipeline.errors import TruthError
from pipeline.model.topomap import Heading, load_map, parse_map
from pipeline.model.truth import load_truth
from pipeline.sim.frames import compass_of_yaw, yaw_of_heading
from pipeline.sim.geometry import inside_any, union_boundary
from pipeline.sim.layout import layout_nodes, straight_runs
from pipeline.sim.rays import cast_rays
from pipeline.sim.world import CORRIDOR, NODE, OUTSIDE, build_world, locate
from tests.helpers import EXAMPLES

EXAMPLE_NAMES = ("koenig96", "hallway", "hospital")


def square_map(lengths: tuple[int, int, int, int]) -> tuple:
    """A loop of four corridors A-B-C-D-A (E, N, W, S) and its lengths."""
    topomap = parse_map(
        {
            "name": "square",
            "nodes": {"A": {}, "B": {}, "C": {"openings": ["N"]}, "D": {}},
            "corridors": {
                "c1": {"from": "A", "to": "B", "heading": "E"},
                "c2": {"from": "B", "to": "C", "heading": "N"},
                "c3": {"from": "C", "to": "D", "heading": "W"},
                "c4": {"from": "D", "to": "A", "heading": "S"},
            },
        },
        source="square.yaml",
    )
    return topomap, dict(zip(("c1", "c2", "c3", "c4"), lengths))


def example(name: str) -> tuple:
    topomap = load_map(EXAMPLES / name / "map.yaml")
    return topomap, load_truth(EXAMPLES / name / "truth.csv", topomap)


SKETCHED = {  # node centres as drawn in the examples' ASCII sketches
    "koenig96": {"A1": (0, 0), "C1": (16, 0), "D2": (21, 7), "C3": (16, 10), "C4": (16, 18), "E4": (24, 18)},
    "hallway": {"W0": (0, 0), "J1": (17, 0), "S1": (17, 6), "J2": (37, 0), "S2": (37, -5), "E0": (50, 0)},
    "hospital": {"AW1": (0, 0), "AX": (22, 10), "L": (30, 10), "ENT": (30, 4), "BE": (54, 6), "T": (46, 40)},
}


def test_layout_walks_corridors_from_the_first_node():
    topomap, lengths = square_map((6, 5, 6, 5))
    xy = layout_nodes(topomap, lengths, "truth.csv")
    for name, expected in {"A": (0, 0), "B": (6, 0), "C": (6, 5), "D": (0, 5)}.items():
        np.testing.assert_allclose(xy[name], expected)


def test_a_loop_that_does_not_close_is_rejected_naming_the_corridor():
    topomap, lengths = square_map((3, 2, 3, 4))
    msg = "truth.csv: corridor c3 does not close the loop: its ends are 2.0 m apart from where the lengths put them"
    with pytest.raises(TruthError, match=f"^{msg}$"):
        layout_nodes(topomap, lengths, "truth.csv")


def test_a_loop_failure_in_a_truth_file_names_the_file(tmp_path, koenig96):
    truth = (EXAMPLES / "koenig96" / "truth.csv").read_text().replace("c7,3", "c7,4").replace("c4,3", "c4,4")
    truth = truth.replace("c8,3", "c8,4")  # keep the group equal, break the geometry
    path = tmp_path / "truth.csv"
    path.write_text(truth)
    lengths = load_truth(path, koenig96)
    with pytest.raises(TruthError, match=rf"^{path}: corridor c\d+ does not close the loop: its ends are 1\.0 m apart"):
        build_world(koenig96, lengths, np.random.default_rng(0), source=str(path))


@pytest.mark.parametrize(
    ("corridors", "lengths", "message"),
    [
        (
            {"a": ("A", "B", "E"), "b": ("B", "C", "N"), "c": ("C", "D", "W"), "d": ("D", "E", "S")},
            {"a": 2, "b": 2, "c": 2, "d": 2},
            "nodes A and E land on the same spot (0, 0) m",
        ),
        (
            {"a": ("A", "B", "E"), "b": ("B", "C", "N"), "c": ("C", "D", "W"), "d": ("D", "E", "S")},
            {"a": 6, "b": 2, "c": 3, "d": 2},
            "node E lies inside corridor a",
        ),
        (
            {"a": ("A", "B", "E"), "c": ("B", "C", "N"), "d": ("C", "D", "W"), "b": ("D", "E", "S")},
            {"a": 6, "c": 3, "d": 3, "b": 6},
            "corridors a and b cross without a junction",
        ),
        (
            {"a": ("A", "B", "E"), "b": ("B", "C", "N"), "c": ("C", "D", "W")},
            {"a": 6, "b": 2, "c": 6},
            "node A and node D are too close: no wall fits between them with corridors up to 2.4 m wide",
        ),
    ],
)
def test_impossible_geometry_is_rejected(corridors, lengths, message):
    topomap = parse_map(
        {
            "name": "bad",
            "nodes": {n: {} for c in corridors.values() for n in c[:2]},
            "corridors": {k: {"from": a, "to": b, "heading": h} for k, (a, b, h) in corridors.items()},
        }
    )
    with pytest.raises(TruthError, match=f"^truth.csv: {re.escape(message)}$"):
        build_world(topomap, lengths, np.random.default_rng(0), source="truth.csv")


def test_union_boundary_of_an_l_shape_is_its_six_walls():
    walls = union_boundary(np.array([[0.0, 0.0, 4.0, 2.0], [2.0, 0.0, 4.0, 6.0]]))
    assert len(walls) == 6
    assert math.isclose(np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]).sum(), 20.0)


def test_cast_rays_against_hand_computed_distances():
    walls = np.array(
        [
            [0.0, 0.0, 4.0, 0.0],
            [4.0, 0.0, 4.0, 4.0],
            [4.0, 4.0, 0.0, 4.0],
            [0.0, 4.0, 0.0, 0.0],
            [3.0, 1.0, 1.0, 3.0],  # a diagonal wall
        ]
    )
    s = math.sqrt(0.5)
    origins = np.array([[1.0, 0.5], [1.0, 2.0], [1.0, 1.0], [3.5, 3.5], [0.5, 0.5], [3.0, 3.5]])
    directions = np.array([[1.0, 0.0], [-s, -s], [s, s], [-s, -s], [0.0, 1.0], [-s, s]])
    hits = cast_rays(walls, origins, directions)
    expected = [3.0, math.sqrt(2), math.sqrt(2), 1.5 * math.sqrt(2), 3.5, 0.5 * math.sqrt(2)]
    np.testing.assert_allclose(hits.range_m, expected, atol=1e-12)
    np.testing.assert_array_equal(hits.wall, [1, 3, 4, 4, 2, 2])
    np.testing.assert_allclose(hits.cos_incidence[[0, 2, 3, 4]], 1.0, atol=1e-12)  # head-on
    np.testing.assert_allclose(hits.cos_incidence[[1, 5]], s, atol=1e-12)  # 45 degrees
    beyond = cast_rays(walls, origins[:1], directions[:1], max_range_m=2.0)
    assert beyond.range_m[0] == math.inf and beyond.wall[0] == -1


@pytest.mark.parametrize("name", EXAMPLE_NAMES)
def test_examples_lay_out_as_sketched_and_are_closed(name):
    topomap, truth = example(name)
    rng = np.random.default_rng(3)
    world = build_world(topomap, truth, rng)
    for n, expected in SKETCHED[name].items():
        np.testing.assert_allclose(world.xy(n), expected)
    # rays from anywhere in free space always meet a wall: the walls have no leak
    rects = world.free_rects
    pick = rects[rng.integers(len(rects), size=3000)]
    points = rng.uniform(pick[:, :2], pick[:, 2:])
    angle = rng.uniform(-math.pi, math.pi, size=len(points))
    hits = cast_rays(world.walls, points, np.column_stack([np.cos(angle), np.sin(angle)]))
    x0, y0, x1, y1 = world.bounds
    assert np.isfinite(hits.range_m).all() and hits.range_m.max() <= math.hypot(x1 - x0, y1 - y0)


def test_corridor_widths_are_drawn_per_straight_run():
    topomap, truth = example("hallway")
    runs = straight_runs(topomap)
    assert len(set(runs.values())) == 3  # the hallway and its two side corridors
    world = build_world(topomap, truth, np.random.default_rng(8))
    widths = dict(zip(world.corridor_names, world.corridor_width_m))
    assert all(1.8 <= w <= 2.4 for w in widths.values())
    assert len({widths[c] for c in topomap.corridors if c.startswith("h")}) == 1


def test_openings_are_gaps_with_a_room_behind_them():
    topomap, lengths = square_map((6, 5, 6, 5))
    world = build_world(topomap, lengths, np.random.default_rng(1))
    c = world.xy("C")
    top = world.node_rects[world.node_names.index("C")][3]
    up = cast_rays(world.walls, c[None], np.array([[0.0, 1.0]]))
    assert up.range_m[0] > top - c[1] + 0.5  # the sensor sees into the room or alcove
    beside = cast_rays(world.walls, c + np.array([[-2.5, 0.0], [-0.8, 0.0]]), np.array([[0.0, 1.0], [0.0, 1.0]]))
    np.testing.assert_allclose(beside.range_m, top - c[1], atol=1e-9)  # corridor wall, door jamb wall
    assert inside_any(world.free_rects, (c + [0.0, top - c[1] + 0.05])[None]).all()  # the gap


def test_locate_names_nodes_and_corridor_positions():
    topomap, lengths = square_map((6, 5, 6, 5))
    world = build_world(topomap, lengths, np.random.default_rng(1))
    points = np.array([[0.0, 0.0], [6.1, 4.9], [2.5, 0.2], [6.0, 3.0], [2.0, 5.0], [3.0, 2.5]])
    place = locate(world, points)
    np.testing.assert_array_equal(place.kind, [NODE, NODE, CORRIDOR, CORRIDOR, CORRIDOR, OUTSIDE])
    names = [world.node_names[i] if k == NODE else world.corridor_names[i] for k, i in zip(place.kind[:5], place.index[:5])]
    assert names == ["A", "C", "c1", "c2", "c3"]
    np.testing.assert_allclose(place.position_m[2:5], [2.5, 3.0, 4.0])
    assert np.isnan(place.position_m[[0, 1, 5]]).all()


def test_compass_headings_and_yaws_agree():
    for h in Heading:
        assert compass_of_yaw(np.array([yaw_of_heading(h) + 0.3]))[0] == h
