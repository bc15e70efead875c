"""The compiled discretiser against its numpy reference: identical reports on a short
simulated log of every example building x sensor x container."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.discretise import discretise
from pipeline.discretise.reference import discretise_reference
from stages.discretise import ray_batches, read_odometry
from stages.ingest import ingest_log
from stages.simulate import simulate_log
from tests.helpers import EXAMPLES

BUILDINGS = ("koenig96", "hallway", "hospital")
SENSORS = ("laser", "sonar")
CONTAINERS = {"mcap": "run.mcap", "ros2db3": "run_db3", "ros1": "run.bag"}


@pytest.mark.parametrize("container", sorted(CONTAINERS))
@pytest.mark.parametrize("sensor", SENSORS)
@pytest.mark.parametrize("building", BUILDINGS)
def test_compiled_reports_are_the_references(tmp_path: Path, building: str, sensor: str, container: str) -> None:
    seed = 1 + BUILDINGS.index(building) + 10 * SENSORS.index(sensor)
    print(f"seed {seed}")
    base = EXAMPLES / building
    log = tmp_path / CONTAINERS[container]
    simulate_log(base / "map.yaml", base / "truth.csv", log, seed=seed, coverage=1, sensor=sensor, fmt=container)
    ingested = ingest_log(log, tmp_path / "ingested")
    odometry = read_odometry(ingested.directory)
    compiled = discretise(odometry, ray_batches(ingested.directory))
    reference = discretise_reference(odometry, ray_batches(ingested.directory, reference=True))
    assert len(compiled) > 20
    assert compiled.odometry_scale == reference.odometry_scale
    for name in ("t_ns", "actions", "reports", "usable"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(reference, name), err_msg=name)


def test_a_log_too_big_to_keep_streams_from_disk_every_pass(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import pyarrow.parquet as pq

    import stages.discretise as stage

    base = EXAMPLES / "koenig96"
    simulate_log(base / "map.yaml", base / "truth.csv", tmp_path / "run.mcap", seed=3, coverage=1)
    directory = ingest_log(tmp_path / "run.mcap", tmp_path / "ingested").directory
    odometry = read_odometry(directory)
    reads = []
    iter_batches = pq.ParquetFile.iter_batches
    monkeypatch.setattr(pq.ParquetFile, "iter_batches", lambda self, *a, **k: reads.append(1) or iter_batches(self, *a, **k))
    kept = discretise(odometry, ray_batches(directory))
    assert len(reads) == 1  # read once, then from memory
    monkeypatch.setattr(stage, "KEEP_BYTES", 0)
    reads.clear()
    streamed = discretise(odometry, ray_batches(directory))
    assert len(reads) == 3
    for name in ("t_ns", "actions", "reports", "usable"):
        np.testing.assert_array_equal(getattr(kept, name), getattr(streamed, name), err_msg=name)
