"""The bulk MCAP path (`pipeline.logs.bulk_columns`) against the per-message one: the same
tables (digests and row groups), the same warnings, the same errors, on logs built to
exercise what it must get right: ties in log time, chunks that overlap in time, every
compression, physics drops and odometry jumps, messages its kernels decline, damaged
chunks and chunk indexes that lie."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from pipeline.errors import LogError
from pipeline.logs import bulk_columns
from pipeline.logs.ingest import write_log_tables
from pipeline.logs.physics import JUMP_SLACK_M, MAX_SPEED_MPS
from pipeline.logs.reader import open_log
from pipeline.logs.writer import LogWriter
from tests.helpers import ACES, SONARS, write_recording

Mangle = Callable[[int, str, bytes], bytes]


def rewrite(
    source: Path,
    target: Path,
    *,
    compression: CompressionType = CompressionType.ZSTD,
    chunk_size: int = 1 << 20,
    order: Callable[[list[tuple[str, int]]], list[int]] | None = None,
    mangle: Mangle | None = None,
) -> Path:
    """`source`'s messages written again with mcap's writer: another compression and chunk
    size, in another order (`order` maps the (topic, log time) of each message, in file
    order, to the order to write them in), some bytes changed (`mangle(i, topic, data)`)."""
    with source.open("rb") as f:
        reader = make_reader(f)
        messages = [(schema, channel, m) for schema, channel, m in reader.iter_messages(log_time_order=False)]
    keys = [(c.topic, m.log_time) for _, c, m in messages]
    sequence = order(keys) if order else list(range(len(messages)))
    with target.open("wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=compression)
        writer.start(profile="ros2", library="test")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, _ in messages:
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
        for i in sequence:
            _, channel, m = messages[i]
            data = mangle(i, channel.topic, m.data) if mangle else m.data
            writer.add_message(channels[channel.id], log_time=m.log_time, data=data, publish_time=m.publish_time)
        writer.finish()
    return target


def outcome(path: Path, out: Path, *, bulk: bool) -> dict[str, Any]:
    """What ingest makes of a log, by one path: tables (digests, rows, row groups, span) or
    the error, and the warnings."""
    out.mkdir(parents=True)
    try:
        opened = open_log(path)
    except LogError as err:
        return {"error": str(err)}
    with opened as log:
        if bulk:
            assert log._bulk_plan() is not None, "the bulk path was not taken"
        try:
            tables = write_log_tables(log, out, bulk=bulk)
        except LogError as err:
            return {"error": str(err), "warnings": list(log.warnings)}
        groups = {
            p.name: [pq.ParquetFile(p).metadata.row_group(g).num_rows for g in range(pq.ParquetFile(p).metadata.num_row_groups)]
            for p in sorted(out.glob("*.parquet"))
        }
        return {
            "digests": tables.digests,
            "log_id": tables.log_id,
            "rows": tables.rows,
            "span": (tables.start_ns, tables.end_ns),
            "mount_warnings": tables.mount_warnings,
            "row_groups": groups,
            "warnings": list(log.warnings),
            "truncated": log.truncated,
        }


def same_both_ways(path: Path, tmp: Path) -> dict[str, Any]:
    bulk = outcome(path, tmp / f"{path.stem}-bulk", bulk=True)
    per_message = outcome(path, tmp / f"{path.stem}-per-message", bulk=False)
    assert bulk == per_message
    return bulk


@pytest.fixture
def declined(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """How many groups the kernels declined (read message by message instead)."""
    count: list[int] = []
    read = bulk_columns._in_bulk

    def counting(*args: Any) -> Any:
        items = read(*args)
        if items is None:
            count.append(1)
        return items

    monkeypatch.setattr(bulk_columns, "_in_bulk", counting)
    return count


@pytest.fixture
def parts(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The kinds of the parts `read_groups` handed over ("Group", "Continuation")."""
    kinds: list[str] = []
    read = bulk_columns.read_groups

    def recording(*args: Any) -> Any:
        for part in read(*args):
            kinds.append(type(part).__name__)
            yield part

    monkeypatch.setattr(bulk_columns, "read_groups", recording)
    return kinds


# --------------------------------------------------------------------------- plain logs


@pytest.mark.parametrize("sensor", ["laser", "sonar"])
@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD])
def test_a_plain_log_gives_the_same_tables_and_warnings(tmp_path: Path, sensor: str, compression: CompressionType, declined: list[int]) -> None:
    base = write_recording(tmp_path / "base.mcap", "mcap", sensor=sensor, steps=3000)
    log = rewrite(base, tmp_path / "log.mcap", compression=compression, chunk_size=64 << 10)
    result = same_both_ways(log, tmp_path)
    assert "digests" in result and result["rows"]["odometry"] == 3000
    assert not declined


def test_the_project_s_own_writer_gives_the_same_tables(tmp_path: Path, declined: list[int]) -> None:
    """Its first chunk holds the schemas and channels too: mcap breaks that one up."""
    same_both_ways(write_recording(tmp_path / "log.mcap", "mcap", steps=6000, beams=361), tmp_path)
    assert not declined


@pytest.mark.skipif(not (ACES / "bag" / "aces.mcap").is_file(), reason=f"{ACES}/bag is not here")
def test_a_real_robot_s_log_gives_the_same_tables(tmp_path: Path) -> None:
    """The ACES building's log (its bag's storage file, read as a plain MCAP)."""
    result = same_both_ways(ACES / "bag" / "aces.mcap", tmp_path)
    assert result["rows"]["scans"] > 400


def test_chunks_that_overlap_in_time_give_the_order_of_the_per_message_path(tmp_path: Path, parts: list[str]) -> None:
    """Odometry written first, then the scans: every chunk of scans overlaps the odometry's."""
    base = write_recording(tmp_path / "base.mcap", "mcap", sensor="sonar", steps=2000)

    def topics_apart(keys: list[tuple[str, int]]) -> list[int]:
        return sorted(range(len(keys)), key=lambda i: (keys[i][0] != "/odom", i))

    def shuffled(keys: list[tuple[str, int]]) -> list[int]:
        return np.random.default_rng(7).permutation(len(keys)).tolist()

    for name, order in (("apart", topics_apart), ("shuffled", shuffled)):
        log = rewrite(base, tmp_path / f"{name}.mcap", chunk_size=16 << 10, order=order)
        result = same_both_ways(log, tmp_path)
        assert result["rows"]["ranges"] == 3 * 400
        assert parts == ["Group"]  # all overlap: one group
        parts.clear()


def _jumpy_log(path: Path) -> Path:
    """Odometry with jumps, stamps that repeat, run back or are zero, values that are not
    finite; scans without beams, with limits crossed, all NaN; echoes out of range; ties."""
    with LogWriter(path, "mcap") as log:
        log.static_transforms(0, [("base_link", "laser", 0.3, 0.0, 0.0)])
        x = 0.0
        for i in range(400):
            t_ns = 1_000_000_000 + i * 50_000_000
            x += 0.02
            if i % 97 == 50:
                x += 40.0  # a jump
            elif i % 97 in (60, 61):  # a step just short of a jump, one just past
                x += (1.0 + (i % 97 - 60.5) * 0.004) * (MAX_SPEED_MPS * 0.05 + JUMP_SLACK_M) - 0.02
            stamp = {7: 0, 8: t_ns - 200_000_000, 9: t_ns - 50_000_000}.get(i % 31, t_ns)
            value = {3: math.nan, 4: math.inf}.get(i % 53, 0.2)
            log.odometry(t_ns, x, 0.0, 0.01 * i, value, 0.04, stamp_ns=stamp)
            if i % 4 == 0:
                beams = 1.0 + np.abs(np.sin(np.arange(60) * 0.3 + i)).astype(np.float32)
                problem = i % 44
                low, high, increment = 0.05, 8.0, 0.05
                if problem == 4:
                    beams = np.zeros(0, np.float32)
                elif problem == 8:
                    low, high = 9.0, 1.0
                elif problem == 12:
                    beams[:] = np.nan
                elif problem == 16:
                    increment = 0.0
                elif problem == 20:
                    low = -1.0
                log.laser_scan(t_ns, beams, -1.5, increment, low, high, stamp_ns=t_ns - (i % 12 == 0) * 300_000_000)
    return path


def test_physics_drops_and_odometry_jumps_are_counted_and_repaired_alike(tmp_path: Path) -> None:
    base = _jumpy_log(tmp_path / "base.mcap")
    for compression in (CompressionType.NONE, CompressionType.ZSTD):
        log = rewrite(base, tmp_path / f"jumpy-{compression.name}.mcap", compression=compression, chunk_size=8 << 10)
        result = same_both_ways(log, tmp_path)
        warnings = " | ".join(result["warnings"])
        assert "jump(s) in the odometry on /odom" in warnings
        assert "a stamp that repeats or goes back in time" in warnings
        assert "no beams" in warnings and "range_min > range_max" in warnings


def test_sonar_ties_across_topics_keep_their_topic_order(tmp_path: Path) -> None:
    """Three sonars and the odometry share every log time, written in reverse topic order."""
    base = write_recording(tmp_path / "base.mcap", "mcap", sensor="sonar", steps=500)

    def reversed_topics(keys: list[tuple[str, int]]) -> list[int]:
        return sorted(range(len(keys)), key=lambda i: (keys[i][1], [-ord(c) for c in keys[i][0]]))

    log = rewrite(base, tmp_path / "ties.mcap", order=reversed_topics, chunk_size=4 << 10)
    result = same_both_ways(log, tmp_path)
    assert result["rows"]["mounts"] == len(SONARS)


# --------------------------------------------------------------------------- what the kernels decline


def test_messages_the_kernels_decline_are_read_message_by_message(tmp_path: Path, declined: list[int]) -> None:
    """A frame name that is not ASCII, a message cut short (undecodable): their groups go
    through the per-message loop, the others stay in bulk."""
    with LogWriter(tmp_path / "base.mcap", "mcap") as log:
        for i in range(3000):
            t_ns = 1_000_000_000 + i * 50_000_000
            log.odometry(t_ns, 0.01 * i, 0.0, 0.0, 0.2, 0.0, frame_id="odöm" if i == 1500 else "odom")
            if i % 5 == 0:
                log.laser_scan(t_ns, np.full(30, 2.0), -1.0, 0.05, 0.1, 5.0)

    def cut_short(i: int, topic: str, data: bytes) -> bytes:
        return data[:40] if topic == "/scan" and i % 700 == 3 else data

    log = rewrite(tmp_path / "base.mcap", tmp_path / "log.mcap", chunk_size=32 << 10, mangle=cut_short)
    result = same_both_ways(log, tmp_path)
    assert any("could not be decoded" in w for w in result["warnings"])
    assert 1 <= len(declined) <= 6  # the few groups of those messages, of many
    assert result["rows"]["odometry"] == 3000


def test_a_big_endian_message_is_decoded_by_the_library_alike(tmp_path: Path) -> None:
    base = write_recording(tmp_path / "base.mcap", "mcap", steps=400)

    def big_endian(i: int, topic: str, data: bytes) -> bytes:
        return b"\x00\x00" + data[2:] if i == 101 else data  # encapsulation CDR_BE: fast reader declines

    same_both_ways(rewrite(base, tmp_path / "be.mcap", mangle=big_endian), tmp_path)


# --------------------------------------------------------------------------- damage


def _chunk_indexes(path: Path) -> list[Any]:
    with path.open("rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


@pytest.mark.parametrize("damage", ["records length", "garbage", "crc"])
def test_a_damaged_chunk_is_lost_and_noted_alike(tmp_path: Path, damage: str) -> None:
    base = write_recording(tmp_path / "base.mcap", "mcap", steps=4000)
    compression = CompressionType.NONE if damage == "crc" else CompressionType.ZSTD
    whole = rewrite(base, tmp_path / "whole.mcap", compression=compression, chunk_size=64 << 10)
    bad = _chunk_indexes(whole)[2]
    data = bytearray(whole.read_bytes())
    records_at = bad.chunk_start_offset + 9 + 8 * 3 + 4 + 4 + len(bad.compression)
    if damage == "records length":
        data[records_at : records_at + 8] = (100 << 20).to_bytes(8, "little")
    elif damage == "garbage":
        data[records_at + 8 : records_at + 72] = bytes(range(64))
    else:
        data[records_at + 8 + 500] ^= 0xFF  # a byte of a message: only the CRC tells
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    result = same_both_ways(damaged, tmp_path)
    assert any(f"1 damaged chunk(s) skipped, their messages lost: at byte {bad.chunk_start_offset}" in w for w in result["warnings"])


def _lie_about(path: Path, index: Any, start_ns: int) -> None:
    """Make the summary's index of a chunk say its messages start at `start_ns`."""
    data = bytearray(path.read_bytes())
    key = struct.pack("<QQQ", index.message_start_time, index.message_end_time, index.chunk_start_offset)
    at = data.rindex(key)
    data[at : at + 8] = struct.pack("<Q", start_ns)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("where", [1, 3, 6])
def test_a_chunk_index_that_lies_about_its_times_gives_the_per_message_order(tmp_path: Path, where: int, parts: list[str]) -> None:
    """The heap pops that chunk late; the rest of the file then comes from the heap too."""
    base = write_recording(tmp_path / "base.mcap", "mcap", sensor="sonar", steps=3000)
    log = rewrite(base, tmp_path / "lies.mcap", compression=CompressionType.LZ4, chunk_size=32 << 10)
    indexes = _chunk_indexes(log)
    assert len(indexes) > where + 2
    lying = indexes[where]
    _lie_about(log, lying, (lying.message_start_time + lying.message_end_time) // 2)
    same_both_ways(log, tmp_path)
    assert parts[-1] == "Continuation" and (where == 1 or 0 < parts.count("Group") < where)


# --------------------------------------------------------------------------- any log


_SPECIAL = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e30, 60.0)


@st.composite
def recordings(draw: st.DrawFn) -> list[tuple[Any, ...]]:
    """Messages, mostly sane: (kind, log time step in ms, stamp offset in ms or None for a
    zero stamp, six values of which one may be spoilt, beams, a jump in metres)."""
    n = draw(st.integers(4, 60))
    out = []
    for _ in range(n):
        kind = draw(st.sampled_from(["odom", "odom", "scan"]))
        step = draw(st.sampled_from([0, 1, 50, 50, 50, 50]))
        stamp = draw(st.sampled_from([0] * 8 + [-100, 30, None]))
        values = draw(st.lists(st.floats(-5.0, 5.0, allow_nan=False, width=32), min_size=6, max_size=6))
        spoilt = draw(st.sampled_from([None] * 10 + list(range(6))))
        if spoilt is not None:
            values[spoilt] = draw(st.sampled_from(_SPECIAL))
        beams = draw(st.sampled_from([0, 1, 3, 6, 6, 6, 20]))
        jump = draw(st.sampled_from([0.0] * 10 + [3.0, -40.0]))
        out.append((kind, step, stamp, values, beams, jump))
    return out


def _write(path: Path, messages: Iterable[tuple[Any, ...]]) -> Path:
    with LogWriter(path, "mcap") as log:
        t_ms, x_m = 1000, 0.0
        for kind, step, stamp, (a, b, c, d, e, f), beams, jump in messages:
            t_ms += step
            t_ns = t_ms * 1_000_000
            stamp_ns = 0 if stamp is None else t_ns + stamp * 1_000_000
            if kind == "odom":
                x_m += 0.01 * step + jump
                yaw = c if not math.isinf(c) else math.nan
                log.odometry(t_ns, x_m + a * 1e-3, b * 1e-3, yaw, d, e, stamp_ns=stamp_ns)
            else:
                ranges = np.abs(np.array([a, b, c, d, e, f][:beams] + [1.0] * max(0, beams - 6), dtype=np.float32))
                log.laser_scan(t_ns, ranges, a, b / 10, abs(c) / 10, abs(d) + 1, stamp_ns=stamp_ns)
    return path


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(messages=recordings(), chunk_bytes=st.sampled_from([300, 2000, 1 << 20]), shuffle=st.booleans(), seed=st.integers(0, 3))
def test_any_log_gives_the_same_tables_both_ways(tmp_path_factory: pytest.TempPathFactory, messages: list, chunk_bytes: int, shuffle: bool, seed: int) -> None:
    tmp = tmp_path_factory.mktemp("any")
    base = _write(tmp / "base.mcap", messages)

    def order(keys: list[tuple[str, int]]) -> list[int]:
        return np.random.default_rng(seed).permutation(len(keys)).tolist() if shuffle else list(range(len(keys)))

    compression = (CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD)[seed % 3]
    log = rewrite(base, tmp / "log.mcap", compression=compression, chunk_size=chunk_bytes, order=order)
    same_both_ways(log, tmp)
