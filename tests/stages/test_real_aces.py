"""The real robot: the ACES log (Radish data set, University of Texas), learned end to end.

Reads ../shared/data/real/aces/ and skips where it is absent, as in a user's clone.
"""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from stages.cli import app
from tests.helpers import ACES

pytestmark = pytest.mark.skipif(not (ACES / "bag").exists(), reason="../shared/data/real/aces is not here")


@pytest.fixture(scope="module")
def aces_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("aces")
    r = CliRunner().invoke(
        app, ["learn", str(ACES / "bag"), "--map", str(ACES / "map.yaml"), "--out", str(out), "--max-m", "40"]
    )
    assert r.exit_code == 0, r.output
    return out, r.output


def test_at_least_10_of_12_corridors_within_1_m(aces_run):
    out, _ = aces_run
    r = CliRunner().invoke(app, ["evaluate", str(out), "--truth", str(ACES / "truth.csv"), "--tolerance-m", "1"])
    assert r.exit_code == 0, r.output
    metrics = pq.read_table(out / "metrics.parquet").to_pylist()[0]
    print(r.output)
    assert metrics["corridors"] == 12
    assert metrics["corridor_mistakes"] <= 2


def test_the_summary_says_how_much_of_the_log_was_used(aces_run):
    out, output = aces_run
    usage = pq.read_table(out / "usage.parquet").to_pylist()
    assert len(usage) == 1 and usage[0]["steps"] > 300
    assert 0.8 < usage[0]["used_fraction"] <= 1.0
    assert f"used {usage[0]['used_steps']} of {usage[0]['steps']} steps" in output
