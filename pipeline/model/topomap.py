"""The topological map a person writes (CONTRACT section 1): loading, validation, queries.

A map is landmarks (nodes) joined by straight, axis-aligned corridors of unknown whole-metre
length. Every problem is reported as one line, `FILE: KEY.PATH: what is wrong`, before
anything is compiled from the map.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from functools import cache
from pathlib import Path
from typing import Any

import jsonschema
from ruamel.yaml import YAML
from ruamel.yaml.error import MarkedYAMLError, YAMLError
from ruamel.yaml.nodes import MappingNode, SequenceNode
from ruamel.yaml.nodes import Node as YamlNode

from pipeline.errors import MapError
from schemas import SCHEMA_DIR

__all__ = [
    "Heading",
    "Node",
    "Corridor",
    "LengthGroup",
    "TopoMap",
    "load_map",
    "parse_map",
    "read_yaml",
    "format_key_path",
    "schema_message",
    "map_to_spec",
]


class Heading(IntEnum):
    """Compass orientation, numbered clockwise so that a right turn adds one."""

    N = 0
    E = 1
    S = 2
    W = 3

    @property
    def opposite(self) -> Heading:
        return Heading((self + 2) % 4)

    def turned(self, quarter_turns_clockwise: int) -> Heading:
        return Heading((self + quarter_turns_clockwise) % 4)

    @property
    def unit(self) -> tuple[int, int]:
        """The unit step (dx, dy) of this heading, x east and y north."""
        return ((0, 1), (1, 0), (0, -1), (-1, 0))[self]


@dataclass(frozen=True)
class Node:
    """A landmark: a junction, corner, dead end or door."""

    name: str
    xy: tuple[float, float] | None = None
    openings: frozenset[Heading] = frozenset()


@dataclass(frozen=True)
class Corridor:
    """A straight corridor from `start` to `end`, leaving `start` towards `heading`."""

    name: str
    start: str
    end: str
    heading: Heading
    min_m: int | None = None
    max_m: int | None = None
    sketch_m: float | None = None
    xy_m: float | None = None
    """Distance between the end nodes' sketch coordinates along the heading, if both have xy."""


@dataclass(frozen=True)
class LengthGroup:
    """Corridors known to be equally long: they share one length distribution.

    `min_m`/`max_m` are the intersection of the members' hard bounds (None where no member
    gives one); `sketch_m` is the mean of the members' guesses and `xy_m` the mean of
    their lengths in the sketch coordinates.
    """

    name: str
    corridors: tuple[str, ...]
    min_m: int | None = None
    max_m: int | None = None
    sketch_m: float | None = None
    xy_m: float | None = None


@dataclass(frozen=True)
class TopoMap:
    """A validated topological map. Every corridor belongs to exactly one `LengthGroup`."""

    name: str
    nodes: Mapping[str, Node]
    corridors: Mapping[str, Corridor]
    groups: tuple[LengthGroup, ...]
    source: str = field(default="<map>", compare=False)
    _group_of: Mapping[str, str] = field(default_factory=dict, repr=False, compare=False)

    def group_of(self, corridor: str) -> LengthGroup:
        """The length group a corridor belongs to."""
        name = self._group_of[corridor]
        return next(g for g in self.groups if g.name == name)

    def exits(self, node: str) -> dict[Heading, str]:
        """The corridors leaving `node`, by the side they leave it on."""
        sides: dict[Heading, str] = {}
        for c in self.corridors.values():
            if c.start == node:
                sides[c.heading] = c.name
            if c.end == node:
                sides[c.heading.opposite] = c.name
        return sides

    def other_end(self, corridor: str, node: str) -> str:
        c = self.corridors[corridor]
        return c.end if c.start == node else c.start


@cache
def _topomap_validator() -> jsonschema.protocols.Validator:
    schema = json.loads((SCHEMA_DIR / "topomap.schema.json").read_text())
    cls = jsonschema.validators.validator_for(schema)
    return cls(schema)


def format_key_path(parts: Iterable[Any]) -> str:
    """`['corridors', 'c7', 'heading']` -> `corridors.c7.heading`; list indices as `[i]`."""
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


_TYPE_NAMES = {
    "object": "a mapping",
    "array": "a list",
    "string": "a string",
    "integer": "a whole number",
    "number": "a number",
    "null": "nothing",
    "boolean": "true or false",
}


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, str):
        return f"the string {value!r}"
    if value is None:
        return "nothing"
    return repr(value)


def schema_message(err: jsonschema.ValidationError) -> str:
    """One readable sentence for a JSON Schema violation."""
    v, inst = err.validator, err.instance
    if v == "enum":
        return f"{inst!r} is not one of {', '.join(map(str, err.validator_value))}"
    if v == "required":
        missing = [k for k in err.validator_value if k not in inst]
        return f"missing required key {missing[0]!r}"
    if v == "additionalProperties":
        allowed = set(err.schema.get("properties", {}))
        extra = sorted(k for k in inst if k not in allowed)
        known = ", ".join(sorted(allowed))
        return f"unknown key {extra[0]!r} (known keys: {known})"
    if v == "type":
        wanted = err.validator_value
        wanted = [wanted] if isinstance(wanted, str) else wanted
        names = " or ".join(_TYPE_NAMES.get(w, w) for w in wanted if w != "null")
        return f"expected {names}, got {_describe(inst)}"
    if v == "pattern":
        return f"{inst!r} is not a valid name (use letters, digits, '_', '.', '-')"
    if v == "minProperties":
        return "must not be empty"
    if v == "minimum":
        return f"{inst!r} is less than {err.validator_value}"
    if v == "exclusiveMinimum":
        return f"{inst!r} must be greater than {err.validator_value}"
    if v in ("minItems", "maxItems"):
        if err.path and err.path[-1] == "xy":
            return "expected [x, y]"
        return f"expected at least {err.validator_value} item(s)"
    if v == "uniqueItems":
        return "lists a value twice"
    return err.message


def _fail(source: str, path: Iterable[Any], problem: str) -> MapError:
    return MapError(f"{source}: {format_key_path(path)}: {problem}")


def read_yaml(path: Path, error: type[Exception] = MapError) -> Any:
    """Parse a YAML 1.2 file (so `N`, `no` and `on` stay strings), errors as one line."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"{path}: cannot read: {err}") from err
    with contextlib.suppress(ValueError, RecursionError):
        return json.loads(text)  # JSON is YAML, and a generated map of thousands of corridors parses 100x faster
    try:
        yaml = YAML(typ="safe", pure=True)
        root = yaml.compose(text)
        _check_expansion(root, path, error)
        return yaml.constructor.construct_document(root) if root is not None else None
    except MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f"line {mark.line + 1}: " if mark is not None else ""
        what = (err.problem or err.context or "invalid YAML").strip()
        raise error(f"{path}: {where}{what}") from err
    except YAMLError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else "invalid YAML"
        raise error(f"{path}: {first}") from err
    except RecursionError:
        raise error(f"{path}: nested too deeply to be a map") from None


MAX_YAML_NODES = 100_000
"""The most values a map file may expand to: a map of thousands of corridors is a few tens
of thousands; aliases (`*x`) that repeat an anchor beyond it are a "billion laughs" bomb."""


def _check_expansion(root: YamlNode | None, path: Path, error: type[Exception]) -> None:
    """Refuse a document whose aliases would expand past MAX_YAML_NODES values, or that
    contains itself, before anything is built from it: the composed graph shares each
    anchored node, so counting it costs one visit a node, however large the expansion."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: YamlNode) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise error(f"{path}: an alias refers to a node that contains it (a recursive YAML document)")
        active.add(key)
        children: Iterable[YamlNode] = ()
        if isinstance(node, MappingNode):
            children = (part for pair in node.value for part in pair)
        elif isinstance(node, SequenceNode):
            children = node.value
        total = 1
        for child in children:
            total += size(child)
            if total > MAX_YAML_NODES:
                raise error(
                    f"{path}: aliases expand the document past {MAX_YAML_NODES:,} values (a YAML alias bomb?); "
                    "write the map without them"
                )
        active.discard(key)
        sizes[key] = total
        return total

    if root is not None:
        size(root)


def _normalise_names(data: Any) -> Any:
    """Node and corridor names written as numbers (`1: {}`) become strings."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for section in ("nodes", "corridors"):
        if isinstance(out.get(section), dict):
            out[section] = {
                (str(k) if isinstance(k, int) and not isinstance(k, bool) else k): v
                for k, v in out[section].items()
            }
    corridors = out.get("corridors")
    if isinstance(corridors, dict):
        for name, c in list(corridors.items()):
            if isinstance(c, dict):
                c = dict(c)
                for key in ("from", "to"):
                    if isinstance(c.get(key), int) and not isinstance(c.get(key), bool):
                        c[key] = str(c[key])
                corridors[name] = c
    groups = out.get("equal_length")
    if isinstance(groups, list):
        out["equal_length"] = [
            [str(m) if isinstance(m, int) and not isinstance(m, bool) else m for m in g]
            if isinstance(g, list)
            else g
            for g in groups
        ]
    return out


def load_map(path: Path | str) -> TopoMap:
    """Read and validate a map file (YAML, or JSON which is YAML)."""
    path = Path(path)
    return parse_map(read_yaml(path), source=str(path))


def parse_map(data: Any, source: str = "<map>", *, check_schema: bool = True) -> TopoMap:
    """Validate parsed map data against the schema and the map's own consistency rules
    (without `check_schema`, the rules alone: for a map that code built from a valid one,
    such as the map check's edited maps, which it builds by the hundred)."""
    data = _normalise_names(data)
    if data is None:
        raise MapError(f"{source}: the file is empty")
    errors = list(_topomap_validator().iter_errors(data)) if check_schema else []
    if errors:
        err = jsonschema.exceptions.best_match(errors)
        raise _fail(source, err.absolute_path, schema_message(err))

    nodes: dict[str, Node] = {}
    for name, spec in data["nodes"].items():
        spec = spec or {}
        xy = tuple(float(v) for v in spec["xy"]) if "xy" in spec else None
        openings = frozenset(Heading[h] for h in spec.get("openings", []))
        nodes[name] = Node(name=name, xy=xy, openings=openings)  # type: ignore[arg-type]

    corridors: dict[str, Corridor] = {}
    taken: dict[tuple[str, Heading], str] = {}
    for name, spec in data["corridors"].items():
        for key in ("from", "to"):
            if spec[key] not in nodes:
                raise _fail(source, ["corridors", name, key], f"unknown node {spec[key]!r}")
        if spec["from"] == spec["to"]:
            raise _fail(source, ["corridors", name], f"goes from node {spec['from']} to itself")
        heading = Heading[spec["heading"]]
        min_m, max_m, sketch = spec.get("min_m"), spec.get("max_m"), spec.get("sketch_m")
        if min_m is not None and max_m is not None and min_m > max_m:
            raise _fail(source, ["corridors", name], f"min_m {min_m} > max_m {max_m}")
        if sketch is not None and (
            (min_m is not None and sketch < min_m) or (max_m is not None and sketch > max_m)
        ):
            raise _fail(
                source,
                ["corridors", name, "sketch_m"],
                f"{sketch:g} is outside the bounds min_m..max_m "
                f"{min_m if min_m is not None else ''}..{max_m if max_m is not None else ''}",
            )
        for node, side in ((spec["from"], heading), (spec["to"], heading.opposite)):
            other = taken.get((node, side))
            if other is not None:
                raise _fail(
                    source,
                    ["corridors", name],
                    f"leaves node {node} on side {side.name}, as corridor {other} does",
                )
            taken[(node, side)] = name
        corridors[name] = Corridor(
            name=name,
            start=spec["from"],
            end=spec["to"],
            heading=heading,
            min_m=min_m,
            max_m=max_m,
            sketch_m=float(sketch) if sketch is not None else None,
            xy_m=_xy_length(nodes[spec["from"]], nodes[spec["to"]], heading),
        )

    for node in nodes.values():
        for side in sorted(node.openings):
            if (node.name, side) in taken:
                raise _fail(
                    source,
                    ["nodes", node.name, "openings"],
                    f"side {side.name} is taken by corridor {taken[(node.name, side)]}",
                )
        if not any(n == node.name for n, _ in taken):
            raise _fail(source, ["nodes", node.name], "no corridor reaches this node")

    groups, group_of = _length_groups(data.get("equal_length", []), corridors, source)
    return TopoMap(
        name=data["name"],
        nodes=nodes,
        corridors=corridors,
        groups=groups,
        source=source,
        _group_of=group_of,
    )


def _length_groups(
    listed: list[list[str]], corridors: Mapping[str, Corridor], source: str
) -> tuple[tuple[LengthGroup, ...], dict[str, str]]:
    """The map's equality groups, plus a singleton group for every other corridor."""
    member_of: dict[str, int] = {}
    for gi, members in enumerate(listed):
        for mi, name in enumerate(members):
            if name not in corridors:
                raise _fail(source, ["equal_length", gi, mi], f"unknown corridor {name!r}")
            if name in member_of:
                where = format_key_path(["equal_length", member_of[name]])
                raise _fail(
                    source, ["equal_length", gi, mi], f"corridor {name!r} is already in {where}"
                )
            member_of[name] = gi

    groups: list[LengthGroup] = []
    for gi, members in enumerate(listed):
        groups.append(_make_group("=".join(members), members, corridors, source, gi))
    for name in corridors:
        if name not in member_of:
            groups.append(_make_group(name, [name], corridors, source, None))
    group_of = {c: g.name for g in groups for c in g.corridors}
    return tuple(groups), group_of


def _make_group(
    name: str,
    members: list[str],
    corridors: Mapping[str, Corridor],
    source: str,
    index: int | None,
) -> LengthGroup:
    lows = [(corridors[m].min_m, m) for m in members if corridors[m].min_m is not None]
    highs = [(corridors[m].max_m, m) for m in members if corridors[m].max_m is not None]
    low = max(lows) if lows else None
    high = min(highs) if highs else None
    if low is not None and high is not None and low[0] > high[0]:
        raise _fail(
            source,
            ["equal_length", index],
            f"bounds contradict: {low[1]} has min_m {low[0]} but {high[1]} has max_m {high[0]}",
        )
    sketches = [corridors[m].sketch_m for m in members if corridors[m].sketch_m is not None]
    drawn = [corridors[m].xy_m for m in members if corridors[m].xy_m is not None]
    return LengthGroup(
        name=name,
        corridors=tuple(members),
        min_m=low[0] if low else None,
        max_m=high[0] if high else None,
        sketch_m=sum(sketches) / len(sketches) if sketches else None,  # type: ignore[arg-type]
        xy_m=sum(drawn) / len(drawn) if drawn else None,  # type: ignore[arg-type]
    )


def _xy_length(start: Node, end: Node, heading: Heading) -> float | None:
    """How long the sketch draws a corridor: its ends' distance along its heading."""
    if start.xy is None or end.xy is None:
        return None
    dx, dy = heading.unit
    along = (end.xy[0] - start.xy[0]) * dx + (end.xy[1] - start.xy[1]) * dy
    return along if along > 0 else None


def map_to_spec(topomap: TopoMap) -> dict[str, Any]:
    """The map as the mapping a person writes (parse_map of it gives the same map)."""
    nodes: dict[str, Any] = {}
    for name, node in topomap.nodes.items():
        entry: dict[str, Any] = {}
        if node.xy is not None:
            entry["xy"] = list(node.xy)
        if node.openings:
            entry["openings"] = [h.name for h in sorted(node.openings)]
        nodes[name] = entry
    corridors: dict[str, Any] = {}
    for name, c in topomap.corridors.items():
        entry = {"from": c.start, "to": c.end, "heading": c.heading.name}
        for key in ("min_m", "max_m", "sketch_m"):
            if getattr(c, key) is not None:
                entry[key] = getattr(c, key)
        corridors[name] = entry
    # every group, singletons too, so that the groups come back in the same order
    groups = [list(g.corridors) for g in topomap.groups]
    return {"name": topomap.name, "nodes": nodes, "corridors": corridors, "equal_length": groups}
