"""A plain MCAP log read in bulk: its chunks whole, their messages found in the bytes and
put in the per-message path's order a group of chunks at a time.

The per-message path (`pipeline.logs.mcap_reader`) pops chunks and messages off one heap
by (log time, chunk offset, place in the chunk) and then orders messages of equal log time
by topic (`pipeline.logs.rows.tie_sorted`). Chunks whose time spans (as their indexes give
them) overlap or touch make a group; no message of a later group can come before one of
an earlier group, so sorting each group's messages by (log time, topic, chunk offset,
place) gives the same order, one group in memory at a time.

`bulk_plan` says whether a file may be read so (a whole summary, unique chunk offsets,
groups of bounded size, every selected channel ROS 2 CDR with a standard layout, or static
transforms); `read_groups` then gives its groups. What is unusual is handed to mcap's own
reader, so it comes out as the per-message path makes it: a chunk that is not plainly
compressed or holds other records is broken up by mcap (a damaged one is lost and noted
as there); a message whose log time lies outside its chunk index's span makes the rest
of the file (from the group before) come from the per-message path's heap.
"""

from __future__ import annotations

import itertools
import struct
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import lz4.frame
import numpy as np
import zstandard
from mcap.records import ChunkIndex, Message

from pipeline.logs.bulk_kernels import scan_records
from pipeline.logs.mcap_reader import McapFile, lost_chunk
from pipeline.logs.rows import tie_sorted
from pipeline.logs.source import RawMessage
from pipeline.logs.types import TF_MESSAGE
from pipeline.logs.wire import cdr_layout

__all__ = ["BulkPlan", "Group", "Continuation", "bulk_plan", "read_groups", "LAYOUTS", "LIBRARY"]

LAYOUTS = ("odometry", "laser", "range", "range_variance")
"""The layouts the kernels read, by index: a channel's kind is its index here..."""
LIBRARY = len(LAYOUTS)
"""...or this, for a channel the library decodes message by message (static transforms)."""
_NOT_SELECTED = -1

_GROUP_BYTES = 256 << 20
"""A file whose chunks overlap in time over more uncompressed bytes than this is read message by message."""
_RECORD_LIMIT = 1 << 30
_CHUNK_HEAD = struct.Struct("<QQQII")  # start and end time, uncompressed size, crc, compression length
_U64 = struct.Struct("<Q")


@dataclass(frozen=True)
class BulkPlan:
    """How to read a file in bulk: its selected topics in tie order, and by channel id
    (arrays indexed by it) each channel's kind (index into `LAYOUTS`, `LIBRARY`, or -1 not
    selected) and the index of its topic in `topics`; the groups of chunks to read, in order."""

    file: McapFile
    kinds: Mapping[str, str]
    topics: tuple[str, ...]
    kind: np.ndarray
    topic_index: np.ndarray
    groups: tuple[tuple[ChunkIndex, ...], ...]

    def raw(self, channel_id: int, log_time_ns: int, data: bytes) -> RawMessage:
        """The message as the per-message path's source yields it."""
        summary = self.file.summary
        assert summary is not None
        channel = summary.channels[channel_id]
        schema = summary.schemas.get(channel.schema_id)
        return RawMessage(channel.topic, log_time_ns, data, *self.file.decoders(schema, channel, self.kinds))


@dataclass(frozen=True)
class Group:
    """The selected messages of a group of chunks, in stream order: each is `buf[start :
    start + length]`; `channel` (id), `log_time` (uint64) per message."""

    buf: np.ndarray
    channel: np.ndarray
    log_time: np.ndarray
    start: np.ndarray
    length: np.ndarray

    def raw(self, plan: BulkPlan) -> Iterator[RawMessage]:
        """The group's messages as the per-message path's source yields them, in stream order."""
        buf = self.buf
        for c, t, s, n in zip(self.channel.tolist(), self.log_time.tolist(), self.start.tolist(), self.length.tolist(), strict=True):
            yield plan.raw(c, t, buf[s : s + n].tobytes())


@dataclass(frozen=True)
class Continuation:
    """The rest of the file as the per-message path reads it (in stream order)."""

    messages: Iterator[RawMessage]


def bulk_plan(file: McapFile, kinds: Mapping[str, str]) -> BulkPlan | None:
    """The plan to read `file` (indexed) in bulk for the selected topics (topic -> type),
    or None where it must be read message by message."""
    summary = file.summary
    if summary is None:
        return None
    chunks = file.chunks_of(kinds)
    if len({ci.chunk_start_offset for ci in chunks}) != len(chunks):
        return None
    groups = _groups(chunks)
    if any(sum(ci.uncompressed_size for ci in group) > _GROUP_BYTES for group in groups):
        return None
    topics = tuple(sorted(kinds))
    size = max(summary.channels, default=0) + 1
    kind = np.full(size, _NOT_SELECTED, dtype=np.int8)
    topic_index = np.zeros(size, dtype=np.int32)
    for cid, channel in summary.channels.items():
        if channel.topic not in kinds:
            continue
        schema = summary.schemas.get(channel.schema_id)
        if schema is None or schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
            return None
        try:
            _, fast = file.decoders(schema, channel, kinds)
        except Exception:  # noqa: BLE001 - mcap_ros2 cannot decode it: the per-message path says so
            return None
        layout = cdr_layout(fast)
        if layout is None and kinds[channel.topic] != TF_MESSAGE:
            return None
        kind[cid] = LIBRARY if layout is None else LAYOUTS.index(layout)
        topic_index[cid] = topics.index(channel.topic)
    return BulkPlan(file, kinds, topics, kind, topic_index, tuple(groups))


def _groups(chunks: Sequence[ChunkIndex]) -> list[tuple[ChunkIndex, ...]]:
    """Chunks in the heap's order, in runs whose time spans overlap or touch."""
    groups: list[tuple[ChunkIndex, ...]] = []
    run: list[ChunkIndex] = []
    end = -1
    for ci in sorted(chunks, key=lambda c: (c.message_start_time, c.chunk_start_offset)):
        if run and ci.message_start_time > end:
            groups.append(tuple(run))
            run = []
        run.append(ci)
        end = max(end, ci.message_end_time) if len(run) > 1 else ci.message_end_time
    if run:
        groups.append(tuple(run))
    return groups


def read_groups(plan: BulkPlan, lost: list[str]) -> Iterator[Group | Continuation]:
    """The file's groups in order, damaged chunks noted in `lost` as the per-message path
    notes them. Each group is held back until the next is read: where a message's log time
    lies outside its chunk's span, the held group and the rest come as a `Continuation`."""
    held: tuple[int, int, Group] | None = None  # its place in plan.groups, len(lost) before it
    for at, chunks in enumerate(plan.groups):
        noted = len(lost)
        group = _read_group(plan, chunks, lost)
        if group is None:
            start, before = (held[0], held[1]) if held is not None else (at, noted)
            del lost[before:]
            rest = itertools.chain.from_iterable(plan.groups[start:])
            yield Continuation(tie_sorted(plan.file.indexed_messages(plan.kinds, rest, lost)))
            return
        if held is not None:
            yield held[2]
        held = (at, noted, group)
    if held is not None:
        yield held[2]


def _read_group(plan: BulkPlan, chunks: Sequence[ChunkIndex], lost: list[str]) -> Group | None:
    """The group's selected messages in stream order; None if one lies outside its chunk's span."""
    parts = []
    for ci in chunks:
        try:
            buf, channel, log_time, start, length = _chunk_messages(plan.file, ci)
        except Exception as err:  # noqa: BLE001 - a damaged chunk makes mcap fail in many ways
            lost.append(lost_chunk(ci, err))
            continue
        selected = channel < len(plan.kind)
        selected[selected] = plan.kind[channel[selected]] != _NOT_SELECTED
        times = log_time[selected]
        if len(times) and (times.min() < ci.message_start_time or times.max() > ci.message_end_time):
            return None
        parts.append((ci.chunk_start_offset, buf, channel[selected], times, start[selected], length[selected]))
    if len(parts) == 1:
        _, buf, channel, log_time, start, length = parts[0]
        order = np.lexsort((plan.topic_index[channel], log_time))
        return Group(buf, channel[order], log_time[order], start[order], length[order])
    bases = np.cumsum([0] + [len(p[1]) for p in parts[:-1]], dtype=np.int64)
    buf = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, np.uint8)
    channel = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0, np.int64)
    log_time = np.concatenate([p[3] for p in parts]) if parts else np.zeros(0, np.uint64)
    start = np.concatenate([p[4] + base for p, base in zip(parts, bases, strict=True)]) if parts else np.zeros(0, np.int64)
    length = np.concatenate([p[5] for p in parts]) if parts else np.zeros(0, np.int64)
    offsets = np.concatenate([np.full(len(p[2]), p[0], np.int64) for p in parts]) if parts else np.zeros(0, np.int64)
    order = np.lexsort((start, offsets, plan.topic_index[channel], log_time))
    return Group(buf, channel[order], log_time[order], start[order], length[order])


def _chunk_messages(file: McapFile, index: ChunkIndex) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A chunk's uncompressed bytes and its messages (channel, log time, start, length), in
    the chunk's order; raises where mcap's reader finds it damaged."""
    data = file.read_chunk(index)
    buf = _plain_chunk(data, index)
    if buf is not None:
        channel, log_time, start, length, plain = scan_records(buf)
        if plain:
            return buf, channel, log_time, start, length
    messages = [r for r in file.chunk_records(index) if isinstance(r, Message)]
    lengths = np.array([len(m.data) for m in messages], dtype=np.int64)
    starts = np.zeros(len(messages), dtype=np.int64)
    np.cumsum(lengths[:-1], out=starts[1:])
    return (
        np.frombuffer(b"".join(m.data for m in messages), dtype=np.uint8),
        np.array([m.channel_id for m in messages], dtype=np.int64),
        np.array([m.log_time for m in messages], dtype=np.uint64),
        starts,
        lengths,
    )


def _plain_chunk(data: bytes, index: ChunkIndex) -> np.ndarray | None:
    """The uncompressed records of a chunk record read whole, when it is plainly one
    (uncompressed, lz4 or zstd, decompressing, its CRC right), else None (mcap decides)."""
    if len(data) != index.chunk_length or len(data) < 9 + _CHUNK_HEAD.size:
        return None
    _, _, uncompressed_size, crc, compression_length = _CHUNK_HEAD.unpack_from(data, 9)
    at = 9 + _CHUNK_HEAD.size + compression_length
    if len(data) < at + 8 or uncompressed_size > _RECORD_LIMIT:
        return None
    compression = data[at - compression_length : at]
    (records_length,) = _U64.unpack_from(data, at)
    if at + 8 + records_length > len(data):
        return None
    records = memoryview(data)[at + 8 : at + 8 + records_length]
    try:
        if compression == b"zstd":
            raw: bytes | memoryview = zstandard.decompress(records, uncompressed_size)
        elif compression == b"lz4":
            raw = lz4.frame.decompress(records)
        elif compression == b"":
            raw = records
        else:
            return None
    except Exception:  # noqa: BLE001 - mcap fails on it too, and says how
        return None
    if crc != 0 and zlib.crc32(raw) != crc:
        return None
    return np.frombuffer(raw, dtype=np.uint8)
