"""Edits of a topological map that a finding suggests, applied to the map as a person wrote it.

An edit works on the parsed YAML mapping (a plain dict from `map_to_spec`, or the
comment-keeping document of a ruamel round-trip load), so that the same edit both builds
the candidate map that is scored and rewrites the user's file for `growbw check --fix`.
"""

from __future__ import annotations

import difflib
import io
from collections.abc import MutableMapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq

from pipeline.errors import MapError
from pipeline.model.topomap import Heading, TopoMap, map_to_spec, parse_map
from pipeline.tables import atomic_write_text

__all__ = [
    "AddOpening",
    "AddSpur",
    "DropSketch",
    "FixedMap",
    "MapEdit",
    "RelaxBounds",
    "RemoveCorridor",
    "RemoveOpening",
    "SetHeading",
    "edited_map",
    "write_fixed_map",
]

Spec = MutableMapping[str, Any]


def _flow_map(items: dict[str, Any] | None = None) -> CommentedMap:
    out = CommentedMap(items or {})
    out.fa.set_flow_style()
    return out


def _flow_seq(items: Sequence[Any]) -> CommentedSeq:
    out = CommentedSeq(items)
    out.fa.set_flow_style()
    return out


def _node(spec: Spec, name: str) -> Spec:
    """A node's entry, made a mapping if the person wrote `J1:`, and kept on one line
    if they wrote `J1: {}`."""
    nodes = spec["nodes"]
    if not isinstance(nodes.get(name), MutableMapping):
        nodes[name] = _flow_map()
    elif isinstance(nodes[name], CommentedMap) and not nodes[name]:
        nodes[name].fa.set_flow_style()
    return nodes[name]


def _remove_side(spec: Spec, node: str, side: Heading) -> None:
    entry = spec["nodes"].get(node)
    if isinstance(entry, MutableMapping) and "openings" in entry:
        kept = [h for h in entry["openings"] if h != side.name]
        if kept:
            entry["openings"] = _flow_seq(kept)
        else:
            del entry["openings"]


@dataclass(frozen=True)
class MapEdit:
    """Base of the edits: `apply` changes a map's mapping in place; `describe` says how."""

    def apply(self, spec: Spec) -> None:  # pragma: no cover - every edit overrides it
        raise NotImplementedError

    def describe(self) -> str:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class AddOpening(MapEdit):
    node: str
    side: Heading

    def apply(self, spec: Spec) -> None:
        entry = _node(spec, self.node)
        sides = [h for h in entry.get("openings", [])]
        if self.side.name not in sides:
            sides.append(self.side.name)
        order = [h.name for h in Heading]
        entry["openings"] = _flow_seq(sorted(sides, key=order.index))

    def describe(self) -> str:
        return f"add {self.side.name} to the openings of node {self.node}"


@dataclass(frozen=True)
class RemoveOpening(MapEdit):
    node: str
    side: Heading

    def apply(self, spec: Spec) -> None:
        _remove_side(spec, self.node, self.side)

    def describe(self) -> str:
        return f"remove {self.side.name} from the openings of node {self.node}"


@dataclass(frozen=True)
class AddSpur(MapEdit):
    """A corridor the map lacks: from `node` towards `side` to a new node, a dead end
    but for its `end_openings` (a door at the end of a stairwell's spur)."""

    node: str
    side: Heading
    new_node: str
    corridor: str
    end_openings: tuple[Heading, ...] = ()

    def apply(self, spec: Spec) -> None:
        _remove_side(spec, self.node, self.side)
        order = [h.name for h in Heading]
        ends = sorted({h.name for h in self.end_openings}, key=order.index)
        spec["nodes"][self.new_node] = _flow_map({"openings": _flow_seq(ends)} if ends else None)
        spec["corridors"][self.corridor] = _flow_map(
            {"from": self.node, "to": self.new_node, "heading": self.side.name}
        )

    def describe(self) -> str:
        ends = "".join(f", with an opening {h.name} at its end" for h in self.end_openings)
        return (
            f"add a corridor {self.corridor} from {self.node} heading {self.side.name} "
            f"to a new node {self.new_node}{ends}"
        )


@dataclass(frozen=True)
class RemoveCorridor(MapEdit):
    """Drop a corridor, and its end nodes that no other corridor reaches."""

    corridor: str

    def apply(self, spec: Spec) -> None:
        corridors = spec["corridors"]
        gone = corridors.pop(self.corridor)
        for end in (gone["from"], gone["to"]):
            if not any(end in (c["from"], c["to"]) for c in corridors.values()):
                del spec["nodes"][end]
        groups = spec.get("equal_length")
        if groups is not None:
            for group in groups:
                if self.corridor in group:
                    group.remove(self.corridor)
            for group in [g for g in groups if len(g) == 0]:
                groups.remove(group)

    def describe(self) -> str:
        return f"remove corridor {self.corridor}"


@dataclass(frozen=True)
class SetHeading(MapEdit):
    corridor: str
    heading: Heading

    def apply(self, spec: Spec) -> None:
        spec["corridors"][self.corridor]["heading"] = self.heading.name

    def describe(self) -> str:
        return f"set the heading of corridor {self.corridor} to {self.heading.name}"


@dataclass(frozen=True)
class DropSketch(MapEdit):
    corridor: str
    learned_m: int

    def apply(self, spec: Spec) -> None:
        entry = spec["corridors"][self.corridor]
        if "sketch_m" in entry:
            entry["sketch_m"] = self.learned_m

    def describe(self) -> str:
        return f"set the sketch_m of corridor {self.corridor} to {self.learned_m}"


@dataclass(frozen=True)
class RelaxBounds(MapEdit):
    """Remove a hard bound (`min_m` or `max_m`) the logs contradict, from the corridor
    and from the others of its equal-length group, `also` (their length is one: a bound
    left on any of them still holds the group)."""

    corridor: str
    key: str
    also: tuple[str, ...] = ()

    def apply(self, spec: Spec) -> None:
        for name in (self.corridor, *self.also):
            spec["corridors"][name].pop(self.key, None)

    def describe(self) -> str:
        others = f" and of {', '.join(self.also)}, of equal length" if self.also else ""
        return f"remove the {self.key} of corridor {self.corridor}{others}"


def edited_map(topomap: TopoMap, edits: Sequence[MapEdit]) -> TopoMap:
    """The map with the edits applied; a MapError if they make an invalid map (the edits
    write only what the schema allows, so the map's consistency rules decide)."""
    spec = map_to_spec(topomap)
    for edit in edits:
        edit.apply(spec)
    return parse_map(spec, source=topomap.source, check_schema=False)


def _block_indents(text: str) -> tuple[int, int]:
    """How a YAML file indents its block mappings and where it puts a block sequence's
    dash under its key (`equal_length:` then `  - [a, b]`: offset 2; `- [a, b]`: 0), from
    the first of each it has; (2, 0), ruamel's own, where it has none."""
    mapping = offset = None
    parent = None  # the indentation of the last `key:` line that opens a block
    for line in text.splitlines():
        stripped = line.lstrip(" ")
        if not stripped or stripped.startswith("#"):
            continue
        indent = len(line) - len(stripped)
        if parent is not None and indent > parent:
            if stripped.startswith("- ") and offset is None:
                offset = indent - parent
            elif not stripped.startswith("-") and mapping is None:
                mapping = indent - parent
        opens = stripped.split("#", 1)[0].rstrip().endswith(":")
        parent = indent if opens else None
        if mapping is not None and offset is not None:
            break
    return mapping or 2, offset or 0


def _round_trip(text: str = "") -> YAML:
    """A comment-keeping YAML reader and writer that indents as `text` does."""
    yaml = YAML(typ="rt", pure=True)
    yaml.preserve_quotes = True
    yaml.width = 4096
    mapping, offset = _block_indents(text)
    yaml.indent(mapping=mapping, sequence=offset + 2, offset=offset)
    return yaml


@dataclass(frozen=True)
class FixedMap:
    """The map `--fix` wrote, and the edits it left out with why (each would have made
    the map invalid, with the edits before it applied)."""

    topomap: TopoMap
    left_out: tuple[tuple[MapEdit, str], ...] = ()


def write_fixed_map(source: Path, edits: Sequence[MapEdit], out: Path) -> FixedMap:
    """Apply the edits to the map file `source` keeping its comments and style, write it to
    `out` (atomically) and return the map it now is, with the edits left out."""
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as err:
        raise MapError(f"{source}: cannot read: {err}") from err
    yaml = _round_trip(text)
    doc = yaml.load(text)
    unedited = _dump(yaml, doc)
    left_out: list[tuple[MapEdit, str]] = []
    for edit in edits:
        trial = yaml.load(_dump(yaml, doc))
        edit.apply(trial)
        try:
            parse_map(_plain(trial), source=str(out))
        except MapError as err:
            left_out.append((edit, str(err).removeprefix(f"{out}: ")))
            continue
        edit.apply(doc)
    text = _as_written(text, unedited, _dump(yaml, doc))
    fixed = parse_map(_plain(yaml.load(text)), source=str(out))
    atomic_write_text(out, text)
    return FixedMap(fixed, tuple(left_out))


def _as_written(source: str, unedited: str, edited: str) -> str:
    """`edited` (the writer's text of the edited map) with every line the edits left alone
    as the person wrote it in `source`: the writer normalises some things (the spaces that
    align `c1:  {...}` under `c10: {...}`), which a fix must not touch. `unedited` is the
    writer's text of the map as it was, so the lines it shares with `edited` are the ones
    no edit changed; a line of it that the writer normalised maps to the source line it
    replaced."""
    src, before, after = source.splitlines(keepends=True), unedited.splitlines(keepends=True), edited.splitlines(keepends=True)
    written: dict[int, str] = {}
    for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(None, before, src, autojunk=False).get_opcodes():
        if tag == "equal" or (tag == "replace" and i2 - i1 == j2 - j1):
            written.update(zip(range(i1, i2), src[j1:j2], strict=True))
    out: list[str] = []
    for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(None, before, after, autojunk=False).get_opcodes():
        out += [written.get(i, before[i]) for i in range(i1, i2)] if tag == "equal" else after[j1:j2]
    text = "".join(out)
    return text if text.endswith("\n") or not text else text + "\n"


def _dump(yaml: YAML, doc: Any) -> str:
    buf = io.StringIO()
    yaml.dump(doc, buf)
    return buf.getvalue()


def _plain(doc: Any) -> Any:
    """A round-trip document as plain dicts and lists, for validation."""
    if isinstance(doc, MutableMapping):
        return {k: _plain(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_plain(v) for v in doc]
    return doc
