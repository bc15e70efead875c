"""Reading MCAP files with mcap itself: indexed when the summary is whole, else record by record.

A plain `.mcap` log is always read here; a ROS 2 bag's MCAP storage only when rosbags
cannot open the bag (cut, or no metadata.yaml). A finished file is read by its chunk
indexes in log time order, one chunk in memory at a time. A file without a usable summary
(the recorder was killed, or the file is cut) is streamed record by record through a
strict file whose short reads raise, so a record cut mid-way is never half-parsed: the
messages before the cut are kept and the cut is noted once.

Only ROS 2 logs are accepted (CDR messages, `ros2msg` schemas), decoded with
`mcap_ros2.decoder.DecoderFactory`, one decoder per channel; a channel whose schema is a
standard Odometry, LaserScan or Range also gets a fast reader (`pipeline.logs.wire`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from mcap.reader import SeekingReader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import get_types_from_msg

from pipeline.errors import LogError
from pipeline.logs.source import Notes, RawMessage, fast_reader_for, guarded, merge_topics, normalize_type, one_line
from pipeline.logs.types import TopicInfo
from pipeline.logs.wire import FastReader

__all__ = ["McapSource"]


class _StrictStream:
    """A file whose short reads raise EOFError, so a record cut mid-way is never half-parsed."""

    def __init__(self, f: BinaryIO) -> None:
        self._f = f

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if n > 0 and len(data) < n:
            msg = f"file ends {n - len(data)} bytes into a record"
            raise EOFError(msg)
        return data


def _mcap_summary(f: BinaryIO) -> Summary | None:
    """The summary section, if the file has a complete one with statistics and chunk indexes."""
    try:
        summary = SeekingReader(f).get_summary()
    except Exception:  # noqa: BLE001 - a cut file has garbage where the footer should be
        return None
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        return None
    return summary


def _messages_of(records: Iterable[Any], schemas: dict[int, Schema], channels: dict[int, Channel]) -> Iterator[Message]:
    """The messages of an MCAP record stream up to its footer, filling in `schemas` and
    `channels` as their records pass (they precede the messages that use them)."""
    for record in records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            yield record
        elif isinstance(record, Footer):
            return


class _McapFile:
    """One MCAP file: indexed (summary, chunk indexes) or read record by record."""

    def __init__(self, path: Path, notes: Notes) -> None:
        self.path = path
        self._notes = notes
        self._factory = DecoderFactory()  # one per file: it caches decoders by schema id
        self._f: BinaryIO = path.open("rb")
        self.summary = _mcap_summary(self._f)
        self._decoders: dict[int, tuple[Callable[[bytes], Any], FastReader | None]] = {}
        self._foreign: dict[str, str] = {}
        self._cut_noted = False

    def close(self) -> None:
        self._f.close()

    def topics(self) -> dict[str, TopicInfo]:
        if self.summary is not None:
            counts = self.summary.statistics.channel_message_counts  # type: ignore[union-attr]
            return self._topics(self.summary.schemas, self.summary.channels.values(), counts)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        counts = Counter[int]()
        try:
            for message in _messages_of(self._records(), schemas, channels):
                counts[message.channel_id] += 1
        except Exception as err:  # noqa: BLE001 - any failure past the summary check is damage
            self._notes.cut(f"{self.path.name}: cut at byte {self._f.tell()} ({one_line(err)}), kept what precedes it")
            self._cut_noted = True
        return self._topics(schemas, channels.values(), counts)

    def _topics(
        self, schemas: Mapping[int, Schema], channels: Iterable[Channel], counts: Mapping[int, int]
    ) -> dict[str, TopicInfo]:
        """Topics by name (a topic may have several channels); notes non-ROS 2 encodings."""
        topics: dict[str, TopicInfo] = {}
        for channel in channels:
            schema = schemas.get(channel.schema_id)
            msgtype = normalize_type(schema.name) if schema else ""
            if channel.message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
                encoding = schema.encoding if schema else "no schema"
                self._foreign[channel.topic] = f"{channel.message_encoding}/{encoding}"
            before = topics.get(channel.topic, TopicInfo(msgtype, 0))
            topics[channel.topic] = TopicInfo(before.msgtype, before.count + counts.get(channel.id, 0))
        return topics

    def check(self, topics: Collection[str]) -> None:
        """LogError if a selected topic is not ROS 2 CDR with a ros2msg schema."""
        for topic in topics:
            if topic in self._foreign:
                msg = f"{self.path}: topic {topic} is {self._foreign[topic]}; MCAP logs must be ROS 2 (cdr, ros2msg)"
                raise LogError(msg)

    def _records(self) -> Iterator[Any]:
        self._f.seek(0)
        return StreamReader(_StrictStream(self._f), record_size_limit=1 << 30).records  # type: ignore[arg-type]

    def messages(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        raw = self._indexed(topics) if self.summary is not None else self._stream(topics)
        yield from guarded(raw, None if self._cut_noted else self._notes, self.path.name)

    def _indexed(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        """By the chunk indexes, in log time order, one chunk in memory at a time."""
        self._f.seek(0)
        reader = SeekingReader(self._f)
        for schema, channel, message in reader.iter_messages(topics=list(topics), log_time_order=True):
            yield self._raw(schema, channel, message, topics)

    def _stream(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        """Record by record (no summary: unfinished or cut); raises where the file is cut."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for message in _messages_of(self._records(), schemas, channels):
            channel = channels[message.channel_id]
            if channel.topic in topics:
                yield self._raw(schemas.get(channel.schema_id), channel, message, topics)

    def _raw(self, schema: Schema | None, channel: Channel, message: Message, topics: Mapping[str, str]) -> RawMessage:
        """The message with its channel's decoders (made once per channel, then cached)."""
        decoders = self._decoders.get(channel.id)
        if decoders is None:
            decode = self._factory.decoder_for(channel.message_encoding, schema)
            if decode is None:
                msg = f"no ROS 2 decoder for topic {channel.topic}"
                raise ValueError(msg)
            decoders = self._decoders[channel.id] = (decode, _fast_reader(schema, channel, topics))
        return RawMessage(channel.topic, message.log_time, message.data, *decoders)


def _fast_reader(schema: Schema | None, channel: Channel, topics: Mapping[str, str]) -> FastReader | None:
    """The fast reader of a channel whose ros2msg schema is a standard message definition."""
    if schema is None or schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
        return None
    msgtype = normalize_type(schema.name)
    try:
        definitions = get_types_from_msg(schema.data.decode(), msgtype)
    except Exception:  # noqa: BLE001 - a schema rosbags cannot parse is only decoded by mcap_ros2
        return None
    return fast_reader_for(channel.topic, msgtype, topics, "cdr", definitions)


class McapSource:
    """MCAP files read with mcap itself: a plain `.mcap`, or the storage of a damaged bag."""

    def __init__(self, files: Sequence[Path], container: str, notes: Notes) -> None:
        self.container = container
        self._files: list[_McapFile] = []
        try:
            for path in files:
                self._files.append(_McapFile(path, notes))
        except OSError:
            self.close()
            raise

    def topics(self) -> dict[str, TopicInfo]:
        return merge_topics(f.topics() for f in self._files)

    def check(self, topics: Collection[str]) -> None:
        for f in self._files:
            f.check(topics)

    def messages(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        for f in self._files:
            yield from f.messages(topics)

    def close(self) -> None:
        for f in self._files:
            f.close()
