"""The map format of CONTRACT section 1: loading, and every rejection's exact message."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.errors import MapError
from pipeline.model.topomap import Heading, load_map
from tests.helpers import ACES, EXAMPLES

GOOD = """\
name: grid-a
nodes:
  J1: {}
  J2: {openings: [N]}
  J3: {xy: [4, 5]}
  J4:
corridors:
  c1: {from: J1, to: J2, heading: E}
  c2: {from: J2, to: J3, heading: S, min_m: 2, max_m: 9}
  c3: {from: J3, to: J4, heading: W, sketch_m: 6}
equal_length:
  - [c1, c3]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "map.yaml"
    path.write_text(text)
    return path


def test_loads_the_contract_example(tmp_path):
    m = load_map(write(tmp_path, GOOD))
    assert m.name == "grid-a"
    assert list(m.nodes) == ["J1", "J2", "J3", "J4"]
    assert m.nodes["J2"].openings == frozenset({Heading.N})
    assert m.nodes["J3"].xy == (4.0, 5.0)
    assert m.corridors["c2"].min_m == 2 and m.corridors["c2"].max_m == 9
    assert m.group_of("c1").name == "c1=c3"
    assert m.group_of("c2").name == "c2"
    assert m.group_of("c3").sketch_m == 6
    assert m.exits("J2") == {Heading.W: "c1", Heading.S: "c2"}


def test_headings_parse_as_strings_not_booleans(tmp_path):
    # YAML 1.1 would read `NO: {}` as false; the map is YAML 1.2
    text = "name: y\nnodes:\n  NO: {}\n  ON: {}\ncorridors:\n  N: {from: NO, to: ON, heading: N}\n"
    m = load_map(write(tmp_path, text))
    assert list(m.nodes) == ["NO", "ON"] and "N" in m.corridors


def test_numeric_names_become_strings(tmp_path):
    text = "name: n\nnodes:\n  1: {}\n  2: {}\ncorridors:\n  10: {from: 1, to: 2, heading: E}\n"
    m = load_map(write(tmp_path, text))
    assert m.corridors["10"].start == "1"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("heading: W, sketch_m", "heading: NE, sketch_m"),
         "map.yaml: corridors.c3.heading: 'NE' is not one of N, E, S, W"),
        (("to: J4", "to: J9"), "map.yaml: corridors.c3.to: unknown node 'J9'"),
        (("from: J1", "from: J7"), "map.yaml: corridors.c1.from: unknown node 'J7'"),
        (("c2: {from: J2, to: J3, heading: S", "c2: {from: J2, to: J3, heading: W"),
         "map.yaml: corridors.c2: leaves node J2 on side W, as corridor c1 does"),
        (("c3: {from: J3, to: J4", "c3: {from: J3, to: J3"),
         "map.yaml: corridors.c3: goes from node J3 to itself"),
        (("- [c1, c3]", "- [c1, c9]"), "map.yaml: equal_length[0][1]: unknown corridor 'c9'"),
        (("- [c1, c3]", "- [c1, c3]\n  - [c2, c1]"),
         "map.yaml: equal_length[1][1]: corridor 'c1' is already in equal_length[0]"),
        (("min_m: 2, max_m: 9", "min_m: 10, max_m: 9"), "map.yaml: corridors.c2: min_m 10 > max_m 9"),
        (("heading: E}", "heading: E, length: 3}"),
         "map.yaml: corridors.c1: unknown key 'length' (known keys: from, heading, max_m, min_m, sketch_m, to)"),
        (("c1: {from: J1, to: J2, heading: E}", "c1: {from: J1, heading: E}"),
         "map.yaml: corridors.c1: missing required key 'to'"),
        (("min_m: 2,", "min_m: 0,"), "map.yaml: corridors.c2.min_m: 0 is less than 1"),
        (("min_m: 2,", "min_m: 2.5,"), "map.yaml: corridors.c2.min_m: expected a whole number, got 2.5"),
        (("openings: [N]", "openings: [N, Q]"), "map.yaml: nodes.J2.openings[1]: 'Q' is not one of N, E, S, W"),
        (("openings: [N]", "openings: [W]"), "map.yaml: nodes.J2.openings: side W is taken by corridor c1"),
        (("xy: [4, 5]", "xy: [4]"), "map.yaml: nodes.J3.xy: expected [x, y]"),
        (("name: grid-a", "title: grid-a"),
         "map.yaml: (top level): unknown key 'title' (known keys: corridors, equal_length, name, nodes)"),
        (("name: grid-a\n", ""), "map.yaml: (top level): missing required key 'name'"),
        (("sketch_m: 6", "sketch_m: -1"), "map.yaml: corridors.c3.sketch_m: -1 must be greater than 0"),
    ],
)
def test_rejections_name_file_key_and_problem(tmp_path, edit, message):
    old, new = edit
    assert old in GOOD
    with pytest.raises(MapError) as err:
        load_map(write(tmp_path, GOOD.replace(old, new, 1)))
    assert str(err.value) == message.replace("map.yaml", str(tmp_path / "map.yaml"))


def test_bounds_that_contradict_a_group(tmp_path):
    text = GOOD.replace("- [c1, c3]", "- [c2, c3]").replace("sketch_m: 6", "min_m: 10")
    with pytest.raises(MapError) as err:
        load_map(write(tmp_path, text))
    assert str(err.value) == (
        f"{tmp_path / 'map.yaml'}: equal_length[0]: bounds contradict: c3 has min_m 10 but c2 has max_m 9"
    )


def test_sketch_outside_hard_bounds(tmp_path):
    text = GOOD.replace("min_m: 2, max_m: 9}", "min_m: 2, max_m: 9, sketch_m: 12}")
    with pytest.raises(MapError, match=r"corridors\.c2\.sketch_m: 12 is outside the bounds min_m\.\.max_m 2\.\.9"):
        load_map(write(tmp_path, text))


def test_unreached_node(tmp_path):
    text = GOOD.replace("  J4:\n", "  J4:\n  J5: {}\n")
    with pytest.raises(MapError, match=r"map\.yaml: nodes\.J5: no corridor reaches this node$"):
        load_map(write(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("", r"map\.yaml: the file is empty"),
        ("name: [unclosed\n", r"map\.yaml: line \d+: "),
        ("name: a\nnodes:\n  J1: {}\n  J1: {}\n", r"map\.yaml: line 4: found duplicate key"),
        ("- just\n- a list\n", r"map\.yaml: \(top level\): expected a mapping, got a list"),
    ],
)
def test_unparseable_files(tmp_path, text, pattern):
    with pytest.raises(MapError, match=pattern):
        load_map(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(MapError, match=r"nothere\.yaml: no such file"):
        load_map(tmp_path / "nothere.yaml")


def test_example_and_real_maps_load():
    m = load_map(EXAMPLES / "koenig96" / "map.yaml")
    assert len(m.corridors) == 21
    assert sorted(len(g.corridors) for g in m.groups) == sorted([4, 3, 3, 2, 4, 2, 1, 2])
    if not (ACES / "map.yaml").exists():
        pytest.skip("../shared/data/real/aces is not here")
    aces = load_map(ACES / "map.yaml")
    assert len(aces.corridors) == 12 and len(aces.groups) == 4


def test_sketch_coordinates_give_a_drawn_length(tmp_path):
    m = load_map(write(tmp_path, GOOD.replace("J1: {}", "J1: {xy: [0, 5]}").replace("J2: {openings: [N]}", "J2: {xy: [7.5, 6], openings: [N]}")))
    assert m.corridors["c1"].xy_m == 7.5  # along the heading; the sideways 1 m is sketchiness
    assert m.corridors["c2"].xy_m == 1.0  # J3 [4, 5] lies 1 m south of J2 [7.5, 6]
    assert m.corridors["c3"].xy_m is None  # J4 has no xy
    assert m.group_of("c1").xy_m == 7.5


def alias_bomb(levels: int) -> str:
    """A "billion laughs" document: each level's list repeats the one before 9 times."""
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, levels)]
    return "\n".join(lines) + "\nname: bomb\nnodes: {J1: {}}\ncorridors: {}\n"


def test_an_alias_bomb_is_refused_before_it_expands(tmp_path):
    # 9**9 = 387 million values if expanded: built, this takes minutes and gigabytes
    with pytest.raises(MapError, match=r"map\.yaml: aliases expand the document past 100,000 values"):
        load_map(write(tmp_path, alias_bomb(9)))


def test_a_recursive_or_deeply_nested_document_is_one_line(tmp_path):
    with pytest.raises(MapError, match=r"map\.yaml: an alias refers to a node that contains it"):
        load_map(write(tmp_path, "a: &a [1, *a]\n"))
    with pytest.raises(MapError, match=r"map\.yaml: nested too deeply"):
        load_map(write(tmp_path, "a: " + "[" * 20000 + "]" * 20000 + "\n"))


def test_a_few_aliases_are_still_allowed(tmp_path):
    text = GOOD.replace("J2: {openings: [N]}", "J2: {openings: &doors [N]}").replace("J4:", "J4: {openings: *doors}")
    topomap = load_map(write(tmp_path, text))
    assert topomap.nodes["J4"].openings == topomap.nodes["J2"].openings
