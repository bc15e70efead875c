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


def _learn(*args: str) -> None:
    r = CliRunner().invoke(app, ["learn", *args, "--map", str(ACES / "map.yaml"), "--max-m", "40", "--no-xy"])
    assert r.exit_code == 0, r.output


def _log_likelihood(out) -> float:
    return pq.read_table(out / "runs.parquet")["log_likelihood"][0].as_py()


def test_topology_alone_gets_at_least_11_of_12_within_1_m(aces_run, tmp_path):
    reports = next((aces_run[0] / "logs").glob("*/reports.parquet"))
    _learn(str(reports), "--out", str(tmp_path / "topology"))
    r = CliRunner().invoke(app, ["evaluate", str(tmp_path / "topology"), "--truth", str(ACES / "truth.csv"), "--tolerance-m", "1"])
    assert r.exit_code == 0, r.output
    assert pq.read_table(tmp_path / "topology" / "metrics.parquet")["corridor_mistakes"][0].as_py() <= 1


def test_bridged_the_truth_explains_the_log_better_than_the_old_wrong_lengths(aces_run, tmp_path):
    """The wrong lengths that topology-only learning used to find (N1 20, N2 18, W1 11,
    W2 17 m) explain the log cut into pieces better than the truth; bridged, worse."""
    reports = next((aces_run[0] / "logs").glob("*/reports.parquet"))
    wrong = {"N": 20, "C": 20, "S": 20}
    rows = [f"{row}1,{wrong[row]}" for row in "NCS"] + [f"{row}2,18" for row in "NCS"]
    rows += [f"{col}1,11" for col in "WME"] + [f"{col}2,17" for col in "WME"]
    (tmp_path / "wrong.csv").write_text("corridor,length_m\n" + "\n".join(rows) + "\n")
    scores = {}
    for bridge in ("0", "4"):
        for name, lengths in (("truth", ACES / "truth.csv"), ("wrong", tmp_path / "wrong.csv")):
            out = tmp_path / f"{name}-{bridge}"
            _learn(str(reports), "--out", str(out), "--fix-lengths", str(lengths), "--bridge-steps", bridge)
            scores[name, bridge] = _log_likelihood(out)
    assert scores["truth", "0"] < scores["wrong", "0"]
    assert scores["truth", "4"] > scores["wrong", "4"] + 5.0
