"""Bad logs through the command line (CONTRACT section 3): one line naming the file, exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from stages.cli import app
from tests.helpers import EXAMPLES, cut, write_recording

MAP = EXAMPLES / "koenig96" / "map.yaml"
TRUTH = EXAMPLES / "koenig96" / "truth.csv"


def learn(log: Path, out: Path):
    return CliRunner().invoke(app, ["learn", str(log), "--map", str(MAP), "--out", str(out)])


def one_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    return lines[0]


@pytest.mark.parametrize(
    ("make", "problem"),
    [
        (lambda p: (p.write_bytes(b"\x00garbage" * 100), p)[1], "not a log"),
        (lambda p: write_recording(p, "mcap", odometry=False), "no odometry"),
        (lambda p: write_recording(p, "mcap", sensor="none"), "no range data"),
    ],
)
def test_a_log_learning_cannot_use(tmp_path, make, problem):
    log = make(tmp_path / "run.mcap")
    r = learn(log, tmp_path / "out")
    assert r.exit_code == 2
    line = one_line(r.output)
    assert line.startswith(str(log)) and problem in line
    assert "Traceback" not in r.output
    assert not (tmp_path / "out" / "runs.parquet").exists()


def test_a_missing_log(tmp_path):
    r = learn(tmp_path / "nothere.mcap", tmp_path / "out")
    assert r.exit_code == 2 and one_line(r.output).startswith(str(tmp_path / "nothere.mcap"))


def test_a_cut_log_is_learned_from_its_prefix_with_a_warning(tmp_path):
    log = tmp_path / "run.mcap"
    r = CliRunner().invoke(app, ["simulate", "--map", str(MAP), "--truth", str(TRUTH), "--out", str(log), "--seed", "2"])
    assert r.exit_code == 0, r.output
    cut(log, 0.6)
    r = learn(log, tmp_path / "out")
    assert r.exit_code == 0, r.output
    assert f"{log}: warning:" in r.output and "cut" in r.output.lower()
    assert (tmp_path / "out" / "corridors.parquet").exists()


def test_a_batch_ingest_marks_the_bad_log_and_goes_on(tmp_path):
    good = write_recording(tmp_path / "good.bag", "ros1")
    bad = tmp_path / "bad.mcap"
    bad.write_text("hello")
    r = CliRunner().invoke(app, ["ingest", str(bad), str(good), "--out", str(tmp_path / "ing")])
    assert r.exit_code == 2
    assert f"{bad}:" in r.output and f"{good}:" in r.output
    assert (tmp_path / "ing" / "logs.parquet").exists()


def test_truth_that_does_not_close_a_loop_is_rejected_by_simulate(tmp_path):
    truth = tmp_path / "truth.csv"
    truth.write_text(TRUTH.read_text().replace("c3,4", "c3,6"))
    r = CliRunner().invoke(app, ["simulate", "--map", str(MAP), "--truth", str(truth), "--out", str(tmp_path / "x.mcap")])
    assert r.exit_code == 2 and str(truth) in one_line(r.output)


def test_bad_topic_override(tmp_path):
    log = write_recording(tmp_path / "run.mcap", "mcap")
    r = CliRunner().invoke(app, ["learn", str(log), "--map", str(MAP), "--out", str(tmp_path / "o"), "--topic", "odometry=/nope"])
    assert r.exit_code == 2 and "/nope" in one_line(r.output)
    r = CliRunner().invoke(app, ["learn", str(log), "--map", str(MAP), "--out", str(tmp_path / "o"), "--topic", "odom"])
    assert r.exit_code == 2 and "--topic" in one_line(r.output)
