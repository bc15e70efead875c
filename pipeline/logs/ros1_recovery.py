"""Reading a ROS 1 bag (format 2.0) record by record, for the bags rosbags cannot open.

rosbags needs a bag's index, which `rosbag record` writes last: a recording that was
killed has none, and a cut bag has a broken one. This parser walks the records from the
bag header on (connections, messages, bz2/lz4/uncompressed chunks), keeps every whole
record before a cut, and recovers the whole records of a cut chunk. It reads the file
twice, never holding more than one chunk: once to count messages per connection (and note
the damage), once to stream the selected topics. Message types come from the definitions
each connection carries, so no typestore has to know them.
"""

from __future__ import annotations

import bz2
import struct
from collections import Counter
from collections.abc import Callable, Collection, Iterator, Mapping
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

import lz4.frame
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from pipeline.errors import LogError
from pipeline.logs.source import Notes, RawMessage, fast_reader_for, merge_topics, one_line, own_typestore
from pipeline.logs.types import TopicInfo

__all__ = ["Ros1ScanSource"]


_OP_MSGDATA, _OP_BAGHEADER, _OP_CHUNK, _OP_CONNECTION = 2, 3, 5, 7
_DAMAGED = (KeyError, IndexError, ValueError, struct.error, OSError, RuntimeError, EOFError)
"""What parsing a damaged ROS 1 record raises (bz2 raises OSError, lz4 RuntimeError)."""


class _Cut(Exception):
    """A ROS 1 record ends early; `partial` holds the bytes that are there."""

    def __init__(self, header: dict[str, bytes] | None, partial: bytes) -> None:
        super().__init__("file ends inside a record")
        self.header = header
        self.partial = partial


def _read_exact(f: BinaryIO, n: int, header: dict[str, bytes] | None = None) -> bytes:
    data = f.read(n)
    if len(data) < n:
        raise _Cut(header, data)
    return data


def _parse_fields(data: bytes) -> dict[str, bytes]:
    """A ROS 1 record header: repeated (uint32 length, `name=value`)."""
    fields: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(data):
        (size,) = struct.unpack_from("<I", data, pos)
        name, _, value = data[pos + 4 : pos + 4 + size].partition(b"=")
        fields[name.decode(errors="replace")] = value
        pos += 4 + size
    return fields


def _bag_records(f: BinaryIO) -> Iterator[tuple[dict[str, bytes], bytes]]:
    """(header fields, data) of each record until a clean end; a cut raises `_Cut`."""
    while head := f.read(4):
        if len(head) < 4:
            raise _Cut(None, b"")
        (size,) = struct.unpack("<I", head)
        header = _parse_fields(_read_exact(f, size))
        (size,) = struct.unpack("<I", _read_exact(f, 4, header))
        yield header, _read_exact(f, size, header)


def _chunk_bytes(header: dict[str, bytes], data: bytes) -> bytes:
    """A chunk's records; a cut chunk gives what can be decompressed of it."""
    compression = header.get("compression", b"none").decode()
    if compression == "none":
        return data
    if compression == "bz2":
        return bz2.BZ2Decompressor().decompress(data)
    if compression == "lz4":
        return lz4.frame.LZ4FrameDecompressor().decompress(data)
    msg = f"unsupported chunk compression {compression!r}"
    raise ValueError(msg)


class _Ros1Connection(NamedTuple):
    topic: str
    msgtype: str
    msgdef: str


class Ros1ScanSource:
    """A ROS 1 bag read record by record: unindexed (unfinished) or cut bags, bz2/lz4 chunks."""

    container = "ros1"

    def __init__(self, path: Path, notes: Notes) -> None:
        self._path = path
        self._notes = notes
        self._f: BinaryIO = path.open("rb")
        try:
            self._start, index_pos = self._bag_header()
            self._connections: dict[int, _Ros1Connection] = {}
            self._counts = Counter[int](conn for conn, _, _ in self._walk(notes.cut))
            self._typestore = self._types()
        except BaseException:
            self._f.close()
            raise
        if index_pos == 0:
            notes.cut(f"{path.name}: no index (the recording did not finish), read it record by record")

    def _bag_header(self) -> tuple[int, int]:
        magic = self._f.readline()
        if magic != b"#ROSBAG V2.0\n":
            msg = f"{self._path}: ROS 1 bag version {magic.strip().decode(errors='replace')!r} is not supported (2.0 is)"
            raise LogError(msg)
        try:
            header, _ = next(_bag_records(self._f))
        except (StopIteration, _Cut) as err:
            msg = f"{self._path}: not a log: the ROS 1 bag header is cut"
            raise LogError(msg) from err
        if header.get("op") != bytes([_OP_BAGHEADER]):
            msg = f"{self._path}: not a log: no ROS 1 bag header"
            raise LogError(msg)
        return self._f.tell(), struct.unpack("<Q", header.get("index_pos", bytes(8))[:8])[0]

    def _types(self) -> Typestore:
        return own_typestore((conn.msgtype, conn.msgdef) for conn in self._connections.values())

    def _walk(self, on_cut: Callable[[str], None]) -> Iterator[tuple[int, int, bytes]]:
        """(connection id, log time ns, data) of each message, in file order; notes a cut."""
        self._f.seek(self._start)
        try:
            for header, data in _bag_records(self._f):
                yield from self._record(header, data, on_cut)
        except _Cut as cut:
            if cut.header is not None and cut.header.get("op") == bytes([_OP_CHUNK]):
                yield from self._record(cut.header, cut.partial, on_cut, partial=True)
            on_cut(f"{self._path.name}: cut at byte {self._f.tell()}, kept the records before the cut")
        except _DAMAGED as err:
            on_cut(f"{self._path.name}: damaged near byte {self._f.tell()} ({one_line(err)}), kept the records before")

    def _record(
        self, header: dict[str, bytes], data: bytes, on_cut: Callable[[str], None], partial: bool = False
    ) -> Iterator[tuple[int, int, bytes]]:
        """Messages of one record (a chunk holds many); a cut chunk gives its whole records."""
        op = header.get("op", b"\x00")[0]
        if op == _OP_CONNECTION:
            self._add_connection(header, data)
        elif op == _OP_MSGDATA:
            sec, nsec = struct.unpack("<II", header["time"][:8])
            yield struct.unpack("<I", header["conn"][:4])[0], sec * 10**9 + nsec, data
        elif op == _OP_CHUNK:
            try:
                inner = BytesIO(_chunk_bytes(header, data))
                for sub_header, sub_data in _bag_records(inner):
                    yield from self._record(sub_header, sub_data, on_cut)
            except (_Cut, *_DAMAGED) as err:
                if not partial:  # a cut chunk is noted once, by the caller
                    on_cut(f"{self._path.name}: a chunk is cut or damaged ({one_line(err)}), kept its first records")

    def _add_connection(self, header: dict[str, bytes], data: bytes) -> None:
        conn = struct.unpack("<I", header["conn"][:4])[0]
        if conn not in self._connections:
            info = _parse_fields(data)
            self._connections[conn] = _Ros1Connection(
                header["topic"].decode(),
                normalize_msgtype(info["type"].decode()),
                info.get("message_definition", b"").decode(),
            )

    def topics(self) -> dict[str, TopicInfo]:
        return merge_topics(
            {c.topic: TopicInfo(c.msgtype, self._counts[conn])} for conn, c in self._connections.items()
        )

    def check(self, topics: Collection[str]) -> None:
        """Nothing to check: every ROS 1 connection carries its message definition."""

    def messages(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        definitions = self._typestore.fielddefs
        decoders = {
            conn: (
                _ros1_deserializer(self._typestore, c.msgtype),
                fast_reader_for(c.topic, c.msgtype, topics, "ros1", definitions),
            )
            for conn, c in self._connections.items()
            if c.topic in topics
        }
        for conn, t_ns, data in self._walk(lambda _: None):  # cuts were noted when counting
            if conn in decoders:
                yield RawMessage(self._connections[conn].topic, t_ns, data, *decoders[conn])

    def close(self) -> None:
        self._f.close()


def _ros1_deserializer(typestore: Typestore, msgtype: str) -> Callable[[bytes], Any]:
    return lambda data: typestore.deserialize_ros1(data, msgtype)
