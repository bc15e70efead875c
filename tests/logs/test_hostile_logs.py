"""Logs made to break ingest (issue 14): special files, leftovers of killed runs, broken
physics, damaged chunks. Each is built with the project's writers in `tmp_path`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from pipeline.errors import LogError
from pipeline.hashing import tree_digest, tree_files
from pipeline.logs.reader import open_log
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
    log = write_recording(tmp_path / "run.mcap", "mcap", steps=4000)
    out = tmp_path / "logs"
    script = "import sys; from stages.ingest import ingest_log; ingest_log(sys.argv[1], sys.argv[2])"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", script, str(log), str(out)], env=env)
    try:
        started = time.monotonic()
        while not list(out.glob(".ingest-*.tmp/*.parquet")) and time.monotonic() - started < 60:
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
