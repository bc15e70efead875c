"""Reading a bag with rosbags' AnyReader: the first choice for ROS 2 bag directories and ROS 1 bags.

AnyReader reads a bag by its index, in time order, and decodes every ROS serialisation;
connections of the standard Odometry, LaserScan and Range get a fast reader as well.
It is the reader for every bag it can open; `pipeline.logs.containers` falls back to the
storage readers (`pipeline.logs.mcap_reader`, `pipeline.logs.db3_recovery`, `pipeline.logs.ros1_recovery`) for
the ones it cannot. A failure while iterating (a cut found late) ends the stream with a note.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator, Mapping
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys.store import Typestore

from pipeline.logs.source import Notes, RawMessage, fast_reader_for, guarded, normalize_type
from pipeline.logs.types import TopicInfo

__all__ = ["RosbagsSource"]


class RosbagsSource:
    """A ROS 2 bag directory or a ROS 1 bag, read with rosbags' AnyReader (indexed, time order)."""

    def __init__(self, path: Path, container: str, notes: Notes, typestore: Typestore) -> None:
        self.container = container
        self._notes = notes
        self._name = path.name
        self._reader = AnyReader([path], default_typestore=typestore)
        self._reader.open()

    def topics(self) -> dict[str, TopicInfo]:
        return {
            name: TopicInfo(normalize_type(info.msgtype or ""), info.msgcount)
            for name, info in self._reader.topics.items()
        }

    def check(self, topics: Collection[str]) -> None:
        """Nothing to check: rosbags decodes every ROS serialisation."""

    def messages(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        connections = [c for c in self._reader.connections if c.topic in topics]
        encoding = "cdr" if self._reader.is2 else "ros1"
        definitions = self._reader.typestore.fielddefs
        readers = {  # one bag: connection ids are unique
            c.id: (
                _deserializer(self._reader, c.msgtype),
                fast_reader_for(c.topic, c.msgtype, topics, encoding, definitions),
            )
            for c in connections
        }
        raw = (
            RawMessage(c.topic, t_ns, data, *readers[c.id])
            for c, t_ns, data in self._reader.messages(connections=connections)
        )
        yield from guarded(raw, self._notes, self._name)

    def close(self) -> None:
        self._reader.close()


def _deserializer(reader: AnyReader, msgtype: str) -> Callable[[bytes], Any]:
    """A connection's decoder: what `reader.deserialize` calls, without finding it each time."""
    deserialize = reader.typestore.deserialize_cdr if reader.is2 else reader.typestore.deserialize_ros1
    return lambda data: deserialize(data, msgtype)
