"""Logs made to break ingest (issue 14): special files, leftovers of killed runs, broken
physics, damaged chunks. Each is built with the project's writers in `tmp_path`."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import LogError
from pipeline.hashing import tree_digest, tree_files
from pipeline.logs.reader import open_log
from pipeline.logs.writer import LogWriter
from pipeline.tables import read_table
from stages.ingest import ingest_log, ingest_logs
from tests.helpers import ROOT, write_recording


@contextmanager
def deadline(seconds: int) -> Iterator[None]:
    """Fail instead of hanging: what blocked before the fix blocks forever."""

    def expired(*_: object) -> None:
        raise TimeoutError(f"still blocked after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_a_fifo_named_like_a_log_is_refused_without_opening_it(tmp_path: Path) -> None:
    fifo = tmp_path / "run.mcap"
    os.mkfifo(fifo)
    with deadline(10), pytest.raises(LogError, match=r"run\.mcap: not a log: a FIFO, not a regular file or a directory"):
        ingest_log(fifo, tmp_path / "out")
    good = write_recording(tmp_path / "good.mcap", "mcap")
    with deadline(20):
        results = ingest_logs([fifo, good], tmp_path / "out")
    assert [r.ok for r in results] == [False, True]
    assert "a FIFO" in str(results[0].error)


def test_a_fifo_inside_a_bag_directory_is_refused_and_never_hashed(tmp_path: Path) -> None:
    bag = write_recording(tmp_path / "bag", "ros2")
    storage = next(bag.glob("*.mcap"))
    storage.unlink()
    os.mkfifo(storage)
    with deadline(10):
        assert storage not in tree_files(bag)
        assert tree_digest(storage) != tree_digest(tmp_path / "other")  # named, never read
        with pytest.raises(LogError, match=r"bag/bag\.mcap: not a log: a FIFO"):
            open_log(bag)


def test_leftovers_of_a_killed_ingest_are_removed_by_the_next_run(tmp_path: Path) -> None:
    log = write_recording(tmp_path / "run.mcap", "mcap", steps=8000)  # a second to read
    out = tmp_path / "logs"
    script = "import sys; from stages.ingest import ingest_log; ingest_log(sys.argv[1], sys.argv[2])"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", script, str(log), str(out)], env=env)
    try:
        started = time.monotonic()
        while not list(out.glob(".ingest-*.tmp/.in-use")) and time.monotonic() - started < 60:
            time.sleep(0.005)
        child.kill()
    finally:
        child.wait()
    left = list(out.glob(".ingest-*.tmp"))
    stale_manifest = out / ".logs.parquet.abc.tmp"
    stale_manifest.write_bytes(b"half a table")
    os.utime(stale_manifest, (time.time() - 3600, time.time() - 3600))
    assert left, "the child was not killed mid-ingest (it finished too fast)"
    result = ingest_log(log, out)
    assert result.ok
    assert not list(out.glob(".ingest-*.tmp")) and not stale_manifest.exists()


def test_a_temporary_in_use_by_a_live_ingest_is_left_alone(tmp_path: Path) -> None:
    from stages.ingest import _work_dir, remove_leftovers  # the lock is what keeps it

    with _work_dir(tmp_path) as live:
        assert remove_leftovers(tmp_path) == []
        assert live.is_dir()
    dead = tmp_path / ".ingest-dead.tmp"
    (dead / "odometry.parquet").parent.mkdir()
    (dead / ".in-use").touch()
    assert remove_leftovers(tmp_path) == [dead]


# --------------------------------------------------------------------------- physics


def drive(path: Path, steps: int = 200, *, odometry=None, scan=None, stamp=None, fmt: str = "mcap") -> Path:
    """A straight drive at 0.2 m/s, odometry at 20 Hz and a 91-beam scan every 5th step;
    `odometry(i, pose)`, `scan(i, fields)` and `stamp(i, t_ns)` (the header stamp of a log
    time) may break step i."""
    with LogWriter(path, fmt) as log:
        for i in range(steps):
            t_ns = 1_000_000_000 + i * 50_000_000
            stamp_ns = stamp(i, t_ns) if stamp else t_ns
            pose = (0.01 * i, 0.0, 0.0, 0.2, 0.0)
            log.odometry(t_ns, *(odometry(i, pose) if odometry else pose), stamp_ns=stamp_ns)
            if i % 5 == 0:
                fields = {
                    "ranges_m": 1.0 + 0.5 * np.abs(np.sin(np.arange(91) * 0.1)),
                    "angle_min_rad": -math.pi / 2, "angle_increment_rad": math.pi / 90,
                    "range_min_m": 0.05, "range_max_m": 8.0,
                }
                log.laser_scan(t_ns, **(scan(i, fields) if scan else fields), stamp_ns=stamp_ns)
    return path


def broken_scans(every: int, **changes):
    return lambda i, f: {**f, **changes} if (i // 5) % every == 0 else f


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"ranges_m": np.zeros(0)}, "no beams"),
        ({"range_min_m": 9.0}, "range_min > range_max"),
        ({"angle_increment_rad": 0.0}, "angle_increment 0"),
        ({"ranges_m": np.full(91, np.nan)}, "no beam within"),
        ({"ranges_m": np.full(91, np.inf)}, "no beam within"),
        ({"ranges_m": np.full(91, -1.0)}, "no beam within"),
        ({"range_max_m": np.inf}, "range limits that are not finite"),
    ],
)
def test_broken_scans_are_dropped_with_a_warning_and_refused_when_all_are(tmp_path: Path, changes, reason) -> None:
    some = drive(tmp_path / "some.mcap", scan=broken_scans(4, **changes))  # 10 of 40 scans broken
    result = ingest_log(some, tmp_path / "out")
    assert result.rows["scans"] == 30
    assert any(f"dropped 10 of 40 messages on /scan: 10 with {reason}" in w for w in result.warnings)
    every = drive(tmp_path / "every.mcap", scan=broken_scans(1, **changes))
    with pytest.raises(LogError, match=rf"every\.mcap: too little usable range data: 0 of 40 messages on /scan .*{reason}"):
        ingest_log(every, tmp_path / "out")


@pytest.mark.parametrize(
    ("stamp", "kept"),
    [
        (lambda i, t: 1_000_000_000, None),  # all equal
        (lambda i, t: 100_000_000_000 - i * 50_000_000, None),  # backwards
        (lambda i, t: t - 75_000_000 if i % 10 == 5 else t, 180),  # every 10th one goes back
    ],
)
def test_stamps_that_stand_still_or_go_back_are_dropped(tmp_path: Path, stamp, kept) -> None:
    log = drive(tmp_path / "run.mcap", stamp=stamp)
    if kept is None:
        with pytest.raises(LogError, match=r"run\.mcap: too little usable odometry: 1 of 200 .*repeats or goes back"):
            ingest_log(log, tmp_path / "out")
        return
    result = ingest_log(log, tmp_path / "out")
    assert result.rows["odometry"] == kept
    assert any("messages on /odom: 20 with a stamp that repeats or goes back in time" in w for w in result.warnings)


@pytest.mark.parametrize(
    "bad",
    [
        (math.inf, 0.0, 0.0, 0.2, 0.0),
        (math.nan, 0.0, 0.0, 0.2, 0.0),
        (0.0, 0.0, math.nan, 0.2, 0.0),
        (0.0, 0.0, 0.0, math.inf, 0.0),
    ],
)
def test_odometry_that_is_not_finite_is_dropped(tmp_path: Path, bad) -> None:
    log = drive(tmp_path / "run.mcap", odometry=lambda i, pose: bad if i % 20 == 7 else pose)
    result = ingest_log(log, tmp_path / "out")
    assert result.rows["odometry"] == 190
    assert any("dropped 10 of 200 messages on /odom: 10 with a position, quaternion or velocity" in w for w in result.warnings)
    x = read_table("odometry", result.directory / "odometry.parquet").column("x_m").to_numpy()
    assert np.isfinite(x).all()


def test_a_quaternion_of_infinities_is_not_finite(tmp_path: Path) -> None:
    from pipeline.logs.convert import planar_yaw

    assert math.isnan(planar_yaw(0.0, 0.0, math.inf, 1.0)) and math.isnan(planar_yaw(math.nan, 0, 0, 1))
    assert planar_yaw(0.0, 0.0, math.sin(0.25), math.cos(0.25)) == pytest.approx(0.5)


@pytest.mark.parametrize("persists", [False, True])
def test_a_jump_of_a_billion_metres_is_taken_out_of_the_path(tmp_path: Path, persists: bool) -> None:
    def jump(i, pose):
        x, *rest = pose
        return (x + 1e9, *rest) if i == 100 or (persists and i > 100) else pose

    result = ingest_log(drive(tmp_path / "run.mcap", odometry=jump), tmp_path / "out")
    jumps = 1 if persists else 2  # a spike jumps out and back
    assert any(f"{jumps} jump(s) in the odometry on /odom (up to 1e+09 m" in w for w in result.warnings)
    x = read_table("odometry", result.directory / "odometry.parquet").column("x_m").to_numpy()
    assert len(x) == 200 and np.abs(np.diff(x)).max() <= 0.0101  # the path goes on at 0.01 m a step
    assert x[-1] == pytest.approx(0.01 * (199 - jumps), abs=1e-6)


def test_a_broken_log_is_learned_from_only_with_a_warning_or_refused_by_the_cli(tmp_path: Path) -> None:
    """The same through `growbw ingest`: exit 2 and one line naming the file, never 0 in silence."""
    every = drive(tmp_path / "every.mcap", scan=broken_scans(1, range_min_m=9.0))
    run = subprocess.run(
        [sys.executable, "-m", "stages.cli", "ingest", str(every), "--out", str(tmp_path / "out")],
        env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120,
    )
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"{every}: too little usable range data: 0 of 40 messages on /scan pass the checks (40 with range_min > range_max)"
    ]


# --------------------------------------------------------------------------- damaged MCAP chunks


def chunked_recording(path: Path) -> tuple[Path, list]:
    """A plain MCAP of several 1 MiB chunks (6000 steps, 361-beam scans), and its chunk indexes."""
    from mcap.reader import SeekingReader

    write_recording(path, "mcap", steps=6000, beams=361)
    with path.open("rb") as f:
        indexes = sorted(SeekingReader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(indexes) >= 3
    return path, indexes


def records_length_offset(index) -> int:
    """Where a chunk's records length (uint64) sits: after opcode, length, 3 uint64, crc, compression."""
    return index.chunk_start_offset + 1 + 8 + 8 * 3 + 4 + 4 + len(index.compression)


@pytest.mark.parametrize("damage", ["records length of 100 MB", "garbage data"])
def test_one_damaged_chunk_loses_only_its_messages(tmp_path: Path, damage: str) -> None:
    whole, indexes = chunked_recording(tmp_path / "whole.mcap")
    complete = ingest_log(whole, tmp_path / "out")
    data = bytearray(whole.read_bytes())
    bad = indexes[1]
    if damage.startswith("records"):
        at = records_length_offset(bad)
        data[at : at + 8] = (100 << 20).to_bytes(8, "little")
    else:
        start = records_length_offset(bad) + 8
        data[start : start + 64] = bytes(range(64))
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    result = ingest_log(damaged, tmp_path / "out")
    lost = complete.rows["odometry"] - result.rows["odometry"]
    assert 0 < lost < complete.rows["odometry"] / 2  # one chunk of several
    assert any(f"damaged.mcap: 1 damaged chunk(s) skipped, their messages lost: at byte {bad.chunk_start_offset}" in w for w in result.warnings)
    after = read_table("odometry", result.directory / "odometry.parquet").column("t_ns").to_numpy()
    assert after.max() == read_table("odometry", complete.directory / "odometry.parquet").column("t_ns").to_numpy().max()


# --------------------------------------------------------------------------- wide scans


def test_scans_of_200000_beams_come_in_batches_bounded_by_their_beams(tmp_path: Path) -> None:
    """Memory follows the bytes: a row group (and a batch read back) holds about 2**20
    beams whatever the number of scans, not 2048 scans of 800 kB each."""
    import pyarrow.parquet as pq

    from stages.discretise import _batch_rows

    wide = drive(tmp_path / "wide.mcap", steps=100, scan=lambda i, f: {**f, "ranges_m": np.full(200_000, 2.0), "angle_increment_rad": 1e-5})
    result = ingest_log(wide, tmp_path / "out")
    scans = pq.ParquetFile(result.directory / "scans.parquet")
    assert scans.metadata.num_rows == 20
    assert max(scans.metadata.row_group(g).num_rows for g in range(scans.metadata.num_row_groups)) <= 6
    assert _batch_rows(scans) == (1 << 20) // 200_000
