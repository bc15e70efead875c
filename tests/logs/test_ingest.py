"""Stage `ingest`: logs -> Parquet per log and the `logs` manifest."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.errors import LogError
from pipeline.logs import ingest
from pipeline.logs import source as logsource
from pipeline.logs.ingest import hash_array
from pipeline.logs.reader import LaserScanRecord, OdometrySample, RangeRecord, open_log
from pipeline.logs.writer import CONTAINER_OF_FORMAT, FORMATS, LogWriter
from pipeline.tables import make_table, read_table, table_schema
from stages.ingest import MANIFEST, ingest_log, ingest_logs
from tests.helpers import ACES, NAMES, SONARS, cut, write_recording


@pytest.fixture(scope="module")
def sonar_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("logs")
    return {fmt: write_recording(root / NAMES[fmt], fmt, sensor="sonar", steps=120) for fmt in FORMATS}


def _tables(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def _mtimes(root: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in root.rglob("*")}


def test_one_recording_gives_one_log_id_and_the_same_tables_in_every_container(
    tmp_path: Path, sonar_logs: dict[str, Path]
) -> None:
    results = {fmt: ingest_log(path, tmp_path / fmt) for fmt, path in sonar_logs.items()}
    assert len({r.log_id for r in results.values()}) == 1
    reference = _tables(results["mcap"].directory)  # type: ignore[arg-type]
    assert sorted(reference) == ["mounts.parquet", "odometry.parquet", "ranges.parquet"]
    for result in results.values():
        assert _tables(result.directory) == reference  # type: ignore[arg-type]
        assert result.rows == {"odometry": 120, "ranges": 72, "mounts": 3}
        assert not result.truncated and result.ok and not result.skipped


def test_tables_have_their_schemas_and_the_mounts_of_tf_static(tmp_path: Path, sonar_logs: dict[str, Path]) -> None:
    result = ingest_log(sonar_logs["ros1"], tmp_path)
    directory = result.directory
    assert directory == tmp_path / str(result.log_id)
    odometry = read_table("odometry", directory / "odometry.parquet")
    assert odometry["t_ns"].to_pylist()[:2] == [1_000_000_000, 1_050_000_000]
    ranges = read_table("ranges", directory / "ranges.parquet").to_pylist()
    assert {r["topic"] for r in ranges} == {f"/{f}" for f, *_ in SONARS}
    assert ranges[0]["field_of_view_rad"] == pytest.approx(0.5)
    mounts = {m["frame_id"]: m for m in read_table("mounts", directory / "mounts.parquet").to_pylist()}
    for frame, x_m, y_m, yaw_rad in SONARS:
        assert mounts[frame]["source"] == "tf_static"
        assert (mounts[frame]["x_m"], mounts[frame]["y_m"]) == (pytest.approx(x_m), pytest.approx(y_m))
        assert mounts[frame]["yaw_rad"] == pytest.approx(yaw_rad)


def test_manifest_has_one_row_per_log(tmp_path: Path, sonar_logs: dict[str, Path]) -> None:
    results = ingest_logs(sonar_logs.values(), tmp_path)
    rows = read_table("logs", tmp_path / MANIFEST).to_pylist()
    assert [r["path"] for r in rows] == sorted(str(p) for p in sonar_logs.values())
    assert {r["container"] for r in rows} == set(CONTAINER_OF_FORMAT.values())
    assert {r["log_id"] for r in rows} == {results[0].log_id}
    row = rows[0]
    assert (row["sensor"], row["odometry_topic"], row["messages"]) == ("sonar", "/odom", 120 + 72 + 1)
    assert row["range_topics"] == ",".join(sorted(f"/{f}" for f, *_ in SONARS))
    assert (row["start_ns"], row["end_ns"]) == (0, 1_000_000_000 + 119 * 50_000_000)
    assert (row["truncated"], row["warnings"]) == (False, "")


def test_ingesting_an_unchanged_log_again_does_nothing(tmp_path: Path, sonar_logs: dict[str, Path]) -> None:
    first = ingest_logs(sonar_logs.values(), tmp_path)
    before = _mtimes(tmp_path)
    lines: list[str] = []
    again = ingest_logs(sonar_logs.values(), tmp_path, progress=lines.append)
    assert all(r.skipped for r in again)
    assert [r.log_id for r in again] == [r.log_id for r in first]
    assert _mtimes(tmp_path) == before
    assert all("unchanged" in line for line in lines)


def test_a_changed_log_is_ingested_again_and_replaces_its_row(tmp_path: Path) -> None:
    path = write_recording(tmp_path / "run.mcap", "mcap", steps=20)
    first = ingest_log(path, tmp_path / "out")
    write_recording(path, "mcap", steps=30)
    second = ingest_log(path, tmp_path / "out")
    assert not second.skipped and second.log_id != first.log_id
    rows = read_table("logs", tmp_path / "out" / MANIFEST).to_pylist()
    assert [r["log_id"] for r in rows] == [second.log_id]


def test_a_batch_marks_failed_logs_and_goes_on(tmp_path: Path, sonar_logs: dict[str, Path]) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("not a log\n")
    no_odometry = write_recording(tmp_path / "no_odom.bag", "ros1", odometry=False, steps=10)
    paths = [text, sonar_logs["ros2"], no_odometry, tmp_path / "missing.mcap"]
    lines: list[str] = []
    results = ingest_logs(paths, tmp_path / "out", progress=lines.append)
    assert [r.ok for r in results] == [False, True, False, False]
    assert results[0].error == f"{text}: not a log: neither MCAP, a ROS 1 bag nor a ROS 2 bag directory"
    assert "no odometry" in str(results[2].error)
    assert "no such file" in str(results[3].error)
    assert sum(line.startswith("failed: ") for line in lines) == 3
    rows = read_table("logs", tmp_path / "out" / MANIFEST).to_pylist()
    assert [r["path"] for r in rows] == [str(sonar_logs["ros2"])]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted([MANIFEST, str(results[1].log_id)])
    with pytest.raises(LogError, match="not a log"):
        ingest_logs(paths, tmp_path / "out", keep_going=False)


def test_a_cut_log_is_ingested_up_to_the_cut_and_marked_truncated(tmp_path: Path) -> None:
    path = write_recording(tmp_path / "cut.bag", "ros1", steps=2000, beams=720)
    cut(path, 0.6)
    result = ingest_log(path, tmp_path / "out")
    assert result.truncated and result.warnings
    assert 600 < result.rows["odometry"] < 2000
    [row] = read_table("logs", tmp_path / "out" / MANIFEST).to_pylist()
    assert row["truncated"] is True
    assert "cut" in row["warnings"]


def test_tables_are_written_in_row_groups_and_ids_do_not_depend_on_them(
    tmp_path: Path, sonar_logs: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    whole = ingest_log(sonar_logs["mcap"], tmp_path / "whole")
    monkeypatch.setattr(ingest, "_BATCH_ROWS", {"odometry": 50, "scans": 7, "ranges": 7})
    batched = ingest_log(sonar_logs["mcap"], tmp_path / "batched")
    assert batched.log_id == whole.log_id
    assert pq.ParquetFile(batched.directory / "odometry.parquet").num_row_groups == 3  # type: ignore[operator]
    assert pq.ParquetFile(batched.directory / "ranges.parquet").num_row_groups == 11  # type: ignore[operator]


def test_laser_scans_table_and_assumed_mount(tmp_path: Path) -> None:
    path = tmp_path / "laser_only.mcap"
    with LogWriter(path, "mcap") as log:  # no /tf_static: the laser is assumed at the origin
        for i in range(10):
            log.odometry(i * 10**8, 0.02 * i, 0, 0, 0.2, 0)
            log.laser_scan(i * 10**8, [1.0, float("nan"), 3.0], -0.1, 0.1, 0.05, 5.0, frame_id="base_laser")
    result = ingest_log(path, tmp_path / "out", topics={"odometry": "/odom", "range": ["/scan"]})
    scans = read_table("scans", result.directory / "scans.parquet")  # type: ignore[operator]
    assert scans.num_rows == 10
    assert scans["ranges_m"][0].as_py()[0::2] == [1.0, 3.0]
    [mount] = read_table("mounts", result.directory / "mounts.parquet").to_pylist()  # type: ignore[operator]
    assert mount == {"frame_id": "base_laser", "x_m": 0.0, "y_m": 0.0, "yaw_rad": 0.0, "source": "assumed"}
    assert any("assumed at the origin" in w for w in result.warnings)
    assert not any(p.name.startswith(".") for p in (tmp_path / "out").iterdir())
    again = ingest_log(path, tmp_path / "out", topics={"odometry": "/odom", "range": ["/scan"]})
    assert again.skipped and again.warnings == result.warnings


def test_a_different_topic_choice_is_not_skipped(tmp_path: Path) -> None:
    path = tmp_path / "two.mcap"
    with LogWriter(path, "mcap") as log:
        for i in range(4):
            log.odometry(i, i, 0, 0, 0, 0)
            log.odometry(i, 0, i, math.pi / 2, 0, 0, topic="/odom_filtered")
            log.laser_scan(i, [1.0], 0.0, 0.1, 0.1, 5.0)
    first = ingest_log(path, tmp_path / "out")
    other = ingest_log(path, tmp_path / "out", topics={"odometry": "/odom_filtered"})
    assert not other.skipped and other.log_id != first.log_id
    assert ingest_log(path, tmp_path / "out", topics={"odometry": "/odom_filtered"}).skipped


def test_the_real_aces_log_is_ingested(tmp_path: Path) -> None:
    bag = ACES / "bag"
    if not bag.is_dir():
        pytest.skip(f"{bag} is not here")
    result = ingest_log(bag, tmp_path)
    assert result.rows == {"odometry": 7374, "scans": 440, "mounts": 1}
    [mount] = read_table("mounts", result.directory / "mounts.parquet").to_pylist()  # type: ignore[operator]
    assert (mount["frame_id"], mount["source"]) == ("base_link", "assumed")
    assert result.warnings == ()


# ----------------------------------------------------------------------------- batched tables, content hash


def _ragged_laser_log(path: Path, fmt: str) -> Path:
    """Scans of 1 to 7 beams from two lasers, non-ASCII frame names, no /tf_static (a scan
    of no beams, or an angle_increment of 0, is dropped: `pipeline.logs.physics`)."""
    with LogWriter(path, fmt) as log:
        for i in range(30):
            t_ns = 10**9 + i * 10**7
            log.odometry(t_ns, 0.1 * i, -0.05 * i, 0.3 * i, 0.5, -0.1, frame_id="odöm")
            if i % 2 == 0:
                ranges = [1.0 + 0.25 * k for k in range(i % 7 + 1)]
                log.laser_scan(t_ns, ranges, -0.5, 0.01 * (i + 1), 0.02, 9.0, frame_id=["laser", "läser_2"][i % 4 // 2])
    return path


_RECORDINGS = {
    "sonar": lambda path, fmt: write_recording(path, fmt, sensor="sonar", steps=120),
    "laser": lambda path, fmt: write_recording(path, fmt),
    "ragged": _ragged_laser_log,
}
_ROW_BY_ROW_IDS = {"sonar": "16eda1ea6067fac6", "laser": "3bf19eaa7b53a69e", "ragged": "19813fd31ba1ffaa"}
"""What the ingest that built its tables row by row from records gave these recordings
(ragged: since its scans have at least one beam)."""


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("recording", sorted(_RECORDINGS))
def test_batched_ingest_gives_the_tables_and_ids_of_the_row_by_row_one(
    tmp_path: Path, recording: str, fmt: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _RECORDINGS[recording](tmp_path / NAMES[fmt], fmt)
    result = ingest_log(path, tmp_path / "out")
    assert result.log_id == _ROW_BY_ROW_IDS[recording]
    monkeypatch.setattr(logsource, "fast_reader", lambda *_: None)  # the libraries decode every message
    for name, expected in _tables_row_by_row(path).items():
        table = read_table(name, result.directory / f"{name}.parquet")  # type: ignore[operator]
        assert table.schema.equals(expected.schema)
        assert table.equals(expected), name


def _tables_row_by_row(path: Path) -> dict[str, pa.Table]:
    """The odometry and range tables as the first ingest built them: a row dict a record."""
    rows: dict[str, list[dict[str, object]]] = {"odometry": [], "scans": [], "ranges": []}
    kinds = {OdometrySample: "odometry", LaserScanRecord: "scans", RangeRecord: "ranges"}
    with open_log(path) as log:
        for topic, t_ns, record in log.messages():
            if type(record) in kinds:
                fields = {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}
                rows[kinds[type(record)]].append({"t_ns": t_ns, "topic": topic} | fields)
    tables = {}
    for name, found in rows.items():
        if found:
            names = table_schema(name).names
            tables[name] = make_table(name, {n: [r[n] for r in found] for n in names})
    return tables


def _hash_row_by_row(column: pa.Array) -> str:
    """The content hash as the first ingest fed it, one row at a time."""
    h = hashlib.sha256()
    for value in column.to_pylist():
        if isinstance(value, list):
            h.update(len(value).to_bytes(8, "little") + np.array(value, dtype=np.float32).tobytes())
        else:
            data = value.encode()
            h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def test_columns_hash_as_they_did_row_by_row(rng: np.random.Generator) -> None:
    beams = [list(rng.normal(size=n).astype(np.float32)) for n in rng.integers(0, 9, 200)]
    beams[3] = []
    same_beams = [list(rng.normal(size=5).astype(np.float32)) for _ in range(50)]
    texts = ["".join(rng.choice(list("ab/_öß✓"), n)) for n in rng.integers(0, 6, 200)]
    for column in (
        pa.array(beams, type=pa.list_(pa.float32())),
        pa.array(same_beams, type=pa.list_(pa.float32())),
        pa.array(texts, type=pa.string()),
        pa.array(["/scan"] * 30, type=pa.string()),
    ):
        for part in (column, column.slice(7, 40), column.slice(len(column) - 1)):
            h = hashlib.sha256()
            hash_array(h, part)
            assert h.hexdigest() == _hash_row_by_row(part)
    h = hashlib.sha256()
    for start in range(0, 200, 64):  # however a column is batched, its hash is the same
        hash_array(h, pa.array(beams[start : start + 64], type=pa.list_(pa.float32())))
    assert h.hexdigest() == _hash_row_by_row(pa.array(beams, type=pa.list_(pa.float32())))
