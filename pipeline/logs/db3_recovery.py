"""Reading ROS 2 sqlite3 storage (`.db3`) without rosbags, down to its pages when it is cut.

When rosbags cannot open a `.db3` bag (a cut file, no metadata.yaml), its storage files
are read here: by query while sqlite can (opened read-only and immutable, so a file
shorter than its header says still opens), and else page by page. A cut breaks the
b-tree and sqlite then reports 'database disk image is malformed', but every table leaf
page before the cut still holds whole rows: `_Db3Pages` reads them directly, as
`sqlite3 .recover` would for the one `messages` table, following overflow pages, one page
in memory at a time. `note_short_db3` tells a cut file by its size, even when what is left
reads fine.
"""

from __future__ import annotations

import sqlite3
import struct
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

from rosbags.typesys.store import Typestore

from pipeline.errors import LogError
from pipeline.logs.source import Notes, RawMessage, fast_reader_for, normalize_type, one_line, own_typestore
from pipeline.logs.types import SQLITE_MAGIC, TopicInfo
from pipeline.logs.wire import FastReader

__all__ = ["Db3Source", "note_short_db3"]


def _sqlite_varint(buf: bytes, pos: int) -> tuple[int, int]:
    value = 0
    for k in range(8):
        byte = buf[pos + k]
        value = (value << 7) | (byte & 0x7F)
        if byte < 0x80:
            return value, pos + k + 1
    return (value << 8) | buf[pos + 8], pos + 9


_INT_SIZES = {1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8}


class _Db3Row(NamedTuple):
    rowid: int
    topic_id: int
    timestamp: int
    page: int


class _Db3Pages:
    """The `messages` rows of a sqlite3 file found by reading its table leaf pages directly.

    What `sqlite3 .recover` does, for one table: a cut file breaks the b-tree (sqlite itself
    then reports 'database disk image is malformed'), but every leaf page before the cut
    still holds whole rows. Rows are recognised by shape (NULL id alias, int, int, blob).
    """

    def __init__(self, path: Path) -> None:
        self._f: BinaryIO = path.open("rb")
        head = self._f.read(100)
        if len(head) < 100 or not head.startswith(SQLITE_MAGIC):
            self._f.close()
            msg = f"{path}: not a sqlite3 file"
            raise LogError(msg)
        page_size = struct.unpack(">H", head[16:18])[0]
        self.page_size = 65536 if page_size == 1 else page_size
        self.usable = self.page_size - head[20]
        self.pages = path.stat().st_size // self.page_size

    def close(self) -> None:
        self._f.close()

    def page(self, number: int) -> bytes:
        self._f.seek((number - 1) * self.page_size)
        return self._f.read(self.page_size)

    def rows(self, topic_ids: Collection[int]) -> list[_Db3Row]:
        """Every message row of these topics, once each, by (timestamp, rowid)."""
        found: dict[int, _Db3Row] = {}
        for number in range(1, self.pages + 1):
            for rowid, payload in self._cells(number):
                parsed = _message_columns(payload)
                if parsed is not None and parsed[0] in topic_ids:
                    found[rowid] = _Db3Row(rowid, parsed[0], parsed[1], number)
        return sorted(found.values(), key=lambda r: (r.timestamp, r.rowid))

    def data(self, row: _Db3Row) -> bytes | None:
        """The message blob of a row, following overflow pages; None if it runs past the cut."""
        for rowid, payload in self._cells(row.page, complete=True):
            if rowid == row.rowid:
                parsed = _message_columns(payload, with_data=True)
                return parsed[2] if parsed is not None else None
        return None

    def _cells(self, number: int, complete: bool = False) -> Iterator[tuple[int, bytes]]:
        page = self.page(number)
        head = 100 if number == 1 else 0
        if len(page) < self.page_size or page[head] != 0x0D:
            return
        (cells,) = struct.unpack_from(">H", page, head + 3)
        if head + 8 + 2 * cells > self.usable:
            return
        for k in range(cells):
            (offset,) = struct.unpack_from(">H", page, head + 8 + 2 * k)
            try:
                cell = self._cell(page, offset, complete)
            except (IndexError, ValueError, struct.error):
                continue
            if cell is not None:
                yield cell

    def _cell(self, page: bytes, offset: int, complete: bool) -> tuple[int, bytes] | None:
        size, pos = _sqlite_varint(page, offset)
        rowid, pos = _sqlite_varint(page, pos)
        local = self._local_size(size)
        payload = page[pos : pos + local]
        if len(payload) < local:
            return None
        if complete and local < size:
            (next_page,) = struct.unpack_from(">I", page, pos + local)
            payload += self._overflow(next_page, size - local)
            if len(payload) != size:
                return None
        return rowid, payload

    def _local_size(self, size: int) -> int:
        usable = self.usable
        if size <= usable - 35:
            return size
        least = (usable - 12) * 32 // 255 - 23
        local = least + (size - least) % (usable - 4)
        return local if local <= usable - 35 else least

    def _overflow(self, number: int, remaining: int) -> bytes:
        parts: list[bytes] = []
        while remaining > 0 and 0 < number <= self.pages:
            page = self.page(number)
            (number,) = struct.unpack_from(">I", page, 0)
            part = page[4 : min(self.usable, 4 + remaining)]
            parts.append(part)
            remaining -= len(part)
        return b"".join(parts)


def _message_columns(payload: bytes, with_data: bool = False) -> tuple[int, int, bytes] | None:
    """(topic_id, timestamp, data) of a `messages` row (id NULL, int, int, blob), else None."""
    try:
        header_size, pos = _sqlite_varint(payload, 0)
        types: list[int] = []
        while pos < header_size:
            serial, pos = _sqlite_varint(payload, pos)
            types.append(serial)
    except IndexError:
        return None
    if len(types) != 4 or types[0] != 0 or types[3] < 12 or types[3] % 2:
        return None
    ints: list[int] = []
    pos = header_size
    for serial in types[1:3]:
        if serial in (8, 9):
            ints.append(serial - 8)
        elif serial in _INT_SIZES:
            width = _INT_SIZES[serial]
            ints.append(int.from_bytes(payload[pos : pos + width], "big", signed=True))
            pos += width
        else:
            return None
    blob = b""
    if with_data:
        blob = payload[pos : pos + (types[3] - 12) // 2]
        if len(blob) != (types[3] - 12) // 2:
            return None
    return ints[0], ints[1], blob


_Decoders = tuple[Callable[[bytes], Any], FastReader | None]
"""A topic's library decoder and its fast reader (None unless its type is standard)."""


class Db3Source:
    """ROS 2 sqlite3 storage read without rosbags: by query when sqlite can, else page by page."""

    container = "ros2-db3"

    def __init__(
        self, files: Sequence[Path], notes: Notes, counts: Mapping[str, int] | None, typestore: Typestore
    ) -> None:
        self._files = list(files)
        self._notes = notes
        self._topic_ids: dict[Path, dict[int, tuple[str, str]]] = {}
        definitions: list[tuple[str, str]] = []
        for path in self._files:
            ids, defs = _db3_topics(path)
            self._topic_ids[path] = ids
            definitions += defs
        self._typestore = own_typestore(definitions, fallback=typestore)
        self._counts = counts

    def topics(self) -> dict[str, TopicInfo]:
        names = {name: msgtype for ids in self._topic_ids.values() for name, msgtype in ids.values()}
        if self._counts is not None:
            return {name: TopicInfo(t, self._counts.get(name, 0)) for name, t in names.items()}
        counts = Counter[str]()
        for path, ids in self._topic_ids.items():
            counts.update({ids[i][0]: n for i, n in _db3_counts(path, ids).items() if i in ids})
        return {name: TopicInfo(t, counts[name]) for name, t in names.items()}

    def check(self, topics: Collection[str]) -> None:
        """Nothing to check: the storage is CDR by definition."""

    def messages(self, topics: Mapping[str, str]) -> Iterator[RawMessage]:
        definitions = self._typestore.fielddefs
        for path in self._files:
            ids = {i: nt for i, nt in self._topic_ids[path].items() if nt[0] in topics}
            decoders = {
                i: (_cdr_deserializer(self._typestore, t), fast_reader_for(topic, t, topics, "cdr", definitions))
                for i, (topic, t) in ids.items()
            }
            yield from self._file_messages(path, ids, decoders)

    def _file_messages(
        self, path: Path, ids: Mapping[int, tuple[str, str]], decoders: Mapping[int, _Decoders]
    ) -> Iterator[RawMessage]:
        count = 0
        try:
            for topic_id, t_ns, data in _db3_query(path, ids):
                count += 1
                yield RawMessage(ids[topic_id][0], t_ns, data, *decoders[topic_id])
            return
        except sqlite3.DatabaseError as err:
            if count:
                self._notes.cut(f"{path.name}: damaged after {count} messages ({one_line(err)}), kept those")
                return
            reason = one_line(err)
        yield from self._salvage(path, ids, decoders, reason)

    def _salvage(
        self, path: Path, ids: Mapping[int, tuple[str, str]], decoders: Mapping[int, _Decoders], reason: str
    ) -> Iterator[RawMessage]:
        pages = _Db3Pages(path)
        try:
            rows = pages.rows(ids)
            lost = 0
            for row in rows:
                data = pages.data(row)
                if data is None:
                    lost += 1
                    continue
                yield RawMessage(ids[row.topic_id][0], row.timestamp, data, *decoders[row.topic_id])
        finally:
            pages.close()
        self._notes.cut(
            f"{path.name}: {reason}, recovered {len(rows) - lost} messages by reading its pages"
        )

    def close(self) -> None:
        """Nothing stays open between calls."""


def _cdr_deserializer(typestore: Typestore, msgtype: str) -> Callable[[bytes], Any]:
    return lambda data: typestore.deserialize_cdr(data, msgtype)


def _db3_connect(path: Path) -> sqlite3.Connection:
    """Read-only, and tolerant of a file shorter than its header says (a cut file)."""
    con = sqlite3.connect(f"file:{path}?mode=ro&immutable=1", uri=True)
    con.execute("PRAGMA writable_schema=ON")  # with immutable=1 nothing is written
    return con


def _db3_topics(path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[str, str]]]:
    """Topic id -> (name, type), and the message definitions the file carries (ROS 2 Iron on)."""
    con = _db3_connect(path)
    try:
        ids = {
            int(i): (str(name), normalize_type(str(msgtype)))
            for i, name, msgtype in con.execute("SELECT id, name, type FROM topics")
        }
        definitions: list[tuple[str, str]] = []
        tables = {row[0] for row in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "message_definitions" in tables:
            rows = con.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
            for msgtype, encoding, text in rows:
                if encoding == "ros2msg" and text:
                    definitions.append((normalize_type(msgtype), text))
    except sqlite3.DatabaseError as err:
        msg = f"{path}: cannot read the topics of this sqlite3 storage ({one_line(err)})"
        raise LogError(msg) from err
    finally:
        con.close()
    return ids, definitions


def _db3_counts(path: Path, ids: Collection[int]) -> dict[int, int]:
    """Messages per topic id: by query, or by reading the pages of a damaged file."""
    con = _db3_connect(path)
    try:
        return {int(i): int(n) for i, n in con.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id")}
    except sqlite3.DatabaseError:
        pages = _Db3Pages(path)
        try:
            return dict(Counter(row.topic_id for row in pages.rows(ids)))
        finally:
            pages.close()
    finally:
        con.close()


def _db3_query(path: Path, ids: Collection[int]) -> Iterator[tuple[int, int, bytes]]:
    con = _db3_connect(path)
    try:
        marks = ",".join("?" * len(ids))
        query = f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) ORDER BY timestamp, id"  # noqa: S608
        for topic_id, t_ns, data in con.execute(query, tuple(ids)):
            yield int(topic_id), int(t_ns), bytes(data)
    finally:
        con.close()


def note_short_db3(files: Iterable[Path], notes: Notes) -> None:
    """A sqlite3 file shorter than its header says was cut, even if what is left reads fine."""
    for path in files:
        with path.open("rb") as f:
            head = f.read(100)
        if len(head) < 100 or not head.startswith(SQLITE_MAGIC):
            continue
        page_size = struct.unpack(">H", head[16:18])[0] or 1
        pages = struct.unpack(">I", head[28:32])[0]
        size = path.stat().st_size
        expected = pages * (65536 if page_size == 1 else page_size)
        if size < expected or size % (65536 if page_size == 1 else page_size):
            notes.cut(f"{path.name}: {size} bytes, its header says {expected}: the file is cut")
