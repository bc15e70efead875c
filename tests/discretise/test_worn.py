"""The discretiser on a simulated worn robot's log: a Pioneer whose odometry's heading
drifts by 2-3 degrees a metre, with a sonar ring and no laser to correct it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from pipeline.discretise import discretise
from pipeline.discretise.reference import discretise_reference
from pipeline.model.params import Action
from stages.discretise import ray_batches, read_odometry
from stages.ingest import ingest_log
from stages.simulate import simulate_log
from tests.helpers import EXAMPLES


def test_a_worn_pioneers_sonar_log_stays_on_the_axes(tmp_path: Path) -> None:
    """Its steps are usable (by the odometry's headings alone, about 60 % were flagged
    off the axes), there are as many turns as the robot truly made, and the numpy
    reference gives the same reports."""
    base = EXAMPLES / "koenig96"
    log = tmp_path / "run.mcap"
    simulate_log(base / "map.yaml", base / "truth.csv", log, seed=1, coverage=1, sensor="sonar", profile="worn-pioneer")
    directory = ingest_log(log, tmp_path / "ingested").directory
    odometry = read_odometry(directory)
    out = discretise(odometry, ray_batches(directory))
    assert out.usable.mean() >= 0.95
    route = pq.read_table(log.with_suffix(".route.parquet"), columns=["heading"])["heading"].to_pylist()
    true_turns = sum(a != b for a, b in zip(route, route[1:]))  # the nearest compass heading, per quarter turn
    turns = int((out.actions != Action.FORWARD).sum())
    assert abs(turns - true_turns) <= 2
    reference = discretise_reference(odometry, ray_batches(directory, reference=True))
    for name in ("t_ns", "actions", "reports", "usable"):
        np.testing.assert_array_equal(getattr(out, name), getattr(reference, name), err_msg=name)
