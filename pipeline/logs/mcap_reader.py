"""Reading MCAP files with mcap itself: indexed when the summary is whole, else as a stream.

A plain `.mcap` log is always read here; a ROS 2 bag's MCAP storage only when rosbags
cannot open the bag (cut, or no metadata.yaml). A finished file is read by its chunk
indexes in log time order (as mcap's `SeekingReader` does), one chunk in memory at a time,
each read within the bounds its index gives: a damaged chunk (a records length that runs
past it, data that does not decompress) is skipped and noted with what it held, and the
chunks after it are kept. A file without a usable summary (the recorder was killed, or the
file is cut) is read by mcap's `NonSeekingReader` through a strict file whose short reads
raise, so a record cut mid-way is never half-parsed: the messages before the cut are kept
and the cut is noted once.

Only ROS 2 logs are accepted (CDR messages, `ros2msg` schemas), decoded with
`mcap_ros2.decoder.DecoderFactory`, one decoder per channel; a channel whose schema is a
standard Odometry, LaserScan or Range also gets a fast reader (`pipeline.logs.wire`).
"""

from __future__ import annotations

import heapq
import io
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from pipeline.errors import LogError
from pipeline.logs.source import (
    Notes,
    RawMessage,
    fast_reader_for,
    guarded,
    merge_topics,
    normalize_type,
    one_line,
    own_typestore,
)
from pipeline.logs.types import TopicInfo
from pipeline.logs.wire import FastReader

__all__ = ["McapSource", "McapFile", "chunk_records", "lost_chunk"]

_RECORD_LIMIT = 1 << 30
"""The largest record read at all (mcap's default is 4 GiB): a chunk is a few MiB."""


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


def chunk_records(f: BinaryIO, index: ChunkIndex) -> list[Any]:
    """The records of the chunk `index` points at, read within its bounds; raises if damaged."""
    f.seek(index.chunk_start_offset)
    data = f.read(index.chunk_length)
    if len(data) < min(index.chunk_length, 9):
        msg = "the file ends inside it"
        raise EOFError(msg)
    stream = ReadDataStream(_StrictStream(io.BytesIO(data[9:])))  # type: ignore[arg-type]  # past opcode and length
    chunk = Chunk.read(stream)
    if chunk.uncompressed_size > _RECORD_LIMIT:  # zstd would allocate what it claims
        msg = f"it claims {chunk.uncompressed_size} bytes uncompressed"
        raise ValueError(msg)
    return breakup_chunk(chunk, validate_crc=True)


def lost_chunk(index: ChunkIndex, err: BaseException) -> str:
    """How a damaged chunk is named in the warning: where it is, its time span and the error."""
    start_s, end_s = index.message_start_time / 1e9, index.message_end_time / 1e9
    return f"at byte {index.chunk_start_offset} ({start_s:.3f}-{end_s:.3f} s, {one_line(err)})"


class McapFile:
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
            for schema, channel, message in self._stream_reader().iter_messages(log_time_order=False):
                channels[channel.id] = channel
                if schema is not None:
                    schemas[schema.id] = schema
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

    def _stream_reader(self) -> NonSeekingReader:
        self._f.seek(0)
        return NonSeekingReader(_StrictStream(self._f), record_size_limit=_RECORD_LIMIT)  # type: ignore[arg-type]

    def messages(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        raw = self._indexed(topics) if self.summary is not None else self._stream(topics)
        yield from guarded(raw, None if self._cut_noted else self._notes, self.path.name)

    def _indexed(
        self, topics: Mapping[str, str], chunks: Iterable[ChunkIndex] | None = None, lost: list[str] | None = None
    ) -> Iterator[RawMessage]:
        """By the chunk indexes, in log time order, one chunk in memory at a time (and those
        that overlap it in time); a damaged chunk is skipped and noted.

        `chunks`: only these of the file's chunks (all by default); `lost`: where to note the
        damaged ones, the caller then warning of them (by default a warning here, at the end)."""
        summary = self.summary
        assert summary is not None
        queue: list[tuple[int, int, int, Any]] = [
            (ci.message_start_time, ci.chunk_start_offset, -1, ci) for ci in (self.chunks_of(topics) if chunks is None else chunks)
        ]
        heapq.heapify(queue)
        wanted = self.wanted_channels(topics)
        damaged: list[str] = [] if lost is None else lost
        while queue:
            _, offset, position, item = heapq.heappop(queue)
            if position >= 0:
                channel = summary.channels[item.channel_id]
                yield self._raw(summary.schemas.get(channel.schema_id), channel, item, topics)
                continue
            try:
                records = chunk_records(self._f, item)
            except Exception as err:  # noqa: BLE001 - a damaged chunk makes mcap fail in many ways
                damaged.append(lost_chunk(item, err))
                continue
            for k, record in enumerate(records):
                if isinstance(record, Message) and record.channel_id in wanted:
                    heapq.heappush(queue, (record.log_time, offset, k, record))
        if lost is None and damaged:
            self._notes.warnings.append(self.damaged_warning(damaged))

    def wanted_channels(self, topics: Collection[str]) -> set[int]:
        """The ids of the channels of `topics` (indexed files only)."""
        assert self.summary is not None
        return {cid for cid, c in self.summary.channels.items() if c.topic in topics}

    def chunks_of(self, topics: Collection[str]) -> list[ChunkIndex]:
        """The chunk indexes that may hold messages of `topics` (indexed files only)."""
        assert self.summary is not None
        wanted = self.wanted_channels(topics)
        return [ci for ci in self.summary.chunk_indexes if not ci.message_index_offsets or wanted & set(ci.message_index_offsets)]

    def damaged_warning(self, lost: Sequence[str]) -> str:
        return f"{self.path.name}: {len(lost)} damaged chunk(s) skipped, their messages lost: {', '.join(lost)}"

    def indexed_messages(self, topics: Mapping[str, str], chunks: Iterable[ChunkIndex], lost: list[str]) -> Iterator[RawMessage]:
        """The messages of some of the file's chunks as `messages` reads them (damaged
        chunks noted in `lost`, for the caller to warn of)."""
        return self._indexed(topics, chunks, lost)

    def chunk_records(self, index: ChunkIndex) -> list[Any]:
        """The records of a chunk as mcap breaks it up; raises if damaged."""
        return chunk_records(self._f, index)

    def read_chunk(self, index: ChunkIndex) -> bytes:
        """The bytes of the chunk record `index` points at (fewer where the file ends)."""
        self._f.seek(index.chunk_start_offset)
        return self._f.read(index.chunk_length)

    def _stream(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        """By mcap's NonSeekingReader (no summary: unfinished or cut); raises where the file is cut."""
        messages = self._stream_reader().iter_messages(topics=list(topics), log_time_order=False)
        for schema, channel, message in messages:
            yield self._raw(schema, channel, message, topics)

    def _raw(self, schema: Schema | None, channel: Channel, message: Message, topics: Mapping[str, str]) -> RawMessage:
        """The message with its channel's decoders (made once per channel, then cached)."""
        return RawMessage(channel.topic, message.log_time, message.data, *self.decoders(schema, channel, topics))

    def decoders(
        self, schema: Schema | None, channel: Channel, topics: Mapping[str, str]
    ) -> tuple[Callable[[bytes], Any], FastReader | None]:
        """The library's decoder and the fast reader (or None) of a channel; ValueError if
        mcap_ros2 has no decoder for it."""
        decoders = self._decoders.get(channel.id)
        if decoders is None:
            decode = self._factory.decoder_for(channel.message_encoding, schema)
            if decode is None:
                msg = f"no ROS 2 decoder for topic {channel.topic}"
                raise ValueError(msg)
            decoders = self._decoders[channel.id] = (decode, _fast_reader(schema, channel, topics))
        return decoders


def _fast_reader(schema: Schema | None, channel: Channel, topics: Mapping[str, str]) -> FastReader | None:
    """The fast reader of a channel whose ros2msg schema is a standard message definition."""
    if schema is None or schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
        return None
    msgtype = normalize_type(schema.name)
    try:
        definitions = own_typestore([(msgtype, schema.data.decode())]).fielddefs
    except Exception:  # noqa: BLE001 - a schema rosbags cannot parse is only decoded by mcap_ros2
        return None
    return fast_reader_for(channel.topic, msgtype, topics, "cdr", definitions)


class McapSource:
    """MCAP files read with mcap itself: a plain `.mcap`, or the storage of a damaged bag."""

    def __init__(self, files: Sequence[Path], container: str, notes: Notes) -> None:
        self.container = container
        self._files: list[McapFile] = []
        try:
            for path in files:
                self._files.append(McapFile(path, notes))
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

    def indexed_file(self) -> McapFile | None:
        """The one file of a plain `.mcap` log when it has a whole summary (what the bulk
        path of `pipeline.logs.mcap_bulk` reads), else None."""
        if self.container != "mcap" or len(self._files) != 1 or self._files[0].summary is None:
            return None
        return self._files[0]

    def close(self) -> None:
        for f in self._files:
            f.close()
