"""What a container backend is: raw messages, damage notes, and the helpers every backend uses.

`pipeline.logs.reader` reads a log through one `Source` per container (`pipeline.logs.mcap_reader`,
`pipeline.logs.rosbags_reader`, `pipeline.logs.ros1_recovery`, `pipeline.logs.db3_recovery`). A source yields
`RawMessage`s, not decoded yet, so that the reader can skip a damaged message and count it;
what was odd about the log (a cut, a missing index) goes into the `Notes` shared by the
source and the reader. This module is that contract, apart from every backend, so that
the backends need not import the reader nor one another.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from pipeline.logs.types import TopicInfo
from pipeline.logs.wire import FastReader, fast_reader

__all__ = [
    "Notes",
    "RawMessage",
    "Source",
    "guarded",
    "one_line",
    "merge_topics",
    "normalize_type",
    "fast_reader_for",
    "own_typestore",
]


@dataclass
class Notes:
    """What was odd about a log, gathered while reading it; `truncated` once a cut is found."""

    warnings: list[str] = field(default_factory=list)
    truncated: bool = False

    def cut(self, message: str) -> None:
        self.truncated = True
        self.warnings.append(message)


class RawMessage(NamedTuple):
    """A message as a source yields it: not decoded yet, so that a bad one can be skipped.

    `decode` is the library's decoder of its connection; `fast`, where the connection's type
    is a standard one, reads its row straight from the bytes (`pipeline.logs.wire`), or None.
    """

    topic: str
    log_time_ns: int
    data: bytes
    decode: Callable[[bytes], Any]
    fast: FastReader | None = None


class Source(Protocol):
    """A container backend: its topics, and its raw messages of some topics, in time order.

    `messages` takes the selected topics with their message types (topic -> type).
    """

    container: str

    def topics(self) -> dict[str, TopicInfo]: ...

    def check(self, topics: Collection[str]) -> None: ...

    def messages(self, topics: Mapping[str, str]) -> Iterator[RawMessage]: ...

    def close(self) -> None: ...


def guarded(raw: Iterable[RawMessage], notes: Notes | None, where: str) -> Iterator[RawMessage]:
    """Yield from a library's reader until it fails; a failure there is damage: note the cut
    (unless `notes` is None: it was noted already, when the topics were counted).

    Any exception counts: a cut file makes mcap, rosbags, sqlite or a decompressor fail in
    many ways. Decoding and conversion happen outside, so our own bugs are not hidden here.
    """
    count = 0
    try:
        for item in raw:
            count += 1
            yield item
    except Exception as err:  # noqa: BLE001 - see the docstring
        if notes is not None:
            notes.cut(f"{where}: cut or damaged after {count} messages ({one_line(err)}), kept those")


def one_line(err: BaseException) -> str:
    """A library's error as a short line, without '; ' (the manifest's warning separator)."""
    text = " ".join(str(err).split()).replace("; ", ", ") or type(err).__name__
    return text if len(text) <= 120 else text[:117] + "..."


def merge_topics(parts: Iterable[Mapping[str, TopicInfo]]) -> dict[str, TopicInfo]:
    """Topics of several files or channels as one: counts of a name added up."""
    merged: dict[str, TopicInfo] = {}
    for part in parts:
        for name, info in part.items():
            count = merged[name].count if name in merged else 0
            merged[name] = TopicInfo(info.msgtype, count + info.count)
    return merged


def normalize_type(name: str) -> str:
    """A message type in ROS 2 style (`pkg/msg/Name`); ROS 1's `pkg/Name` is converted."""
    return normalize_msgtype(name) if name.count("/") == 1 else name


def fast_reader_for(
    topic: str, msgtype: str, topics: Mapping[str, str], encoding: str, definitions: Mapping[str, Any]
) -> FastReader | None:
    """The fast reader of a connection of `topic` carrying `msgtype` (`definitions` by type
    name, as rosbags parses them), if it is the type selected for the topic and standard."""
    msgtype = normalize_type(msgtype)
    return fast_reader(msgtype, encoding, definitions) if topics.get(topic) == msgtype else None


def own_typestore(definitions: Iterable[tuple[str, str]], fallback: Typestore | None = None) -> Typestore:
    """A typestore of the message definitions a log carries itself, as (type, text) pairs
    (a ROS 1 connection's msgdef, a ROS 2 bag's or an MCAP schema's ros2msg text): what its
    messages were written with, whatever rosbags' stores hold. `fallback` if it carries none."""
    types: dict[str, Any] = {}
    for msgtype, text in definitions:
        types |= get_types_from_msg(text, msgtype)
    if not types and fallback is not None:
        return fallback
    typestore = get_typestore(Stores.EMPTY)
    typestore.register(types)
    return typestore
