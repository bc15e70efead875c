"""Fixtures of the log tests."""

from __future__ import annotations

import pytest

from pipeline.logs.ingest import write_log_tables
from pipeline.logs.reader import open_log
from tests.helpers import write_recording


@pytest.fixture(scope="session", autouse=True)
def _bulk_kernels_compiled(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Ingest a laser and a sonar MCAP once before any test: on a machine without numba's
    cache the bulk path's kernels compile then (seconds), not inside a test's deadline."""
    root = tmp_path_factory.mktemp("warm")
    for sensor in ("laser", "sonar"):
        log = write_recording(root / f"{sensor}.mcap", "mcap", sensor=sensor, steps=20)
        out = root / sensor
        out.mkdir()
        with open_log(log) as opened:
            write_log_tables(opened, out)
