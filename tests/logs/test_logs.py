"""Log reading and writing: round trips in every container, each error branch, cut logs."""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Schema
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from pipeline.errors import LogError
from pipeline.logs import source as logsource
from pipeline.logs.convert import row_of
from pipeline.logs.reader import (
    LASER_SCAN,
    ODOMETRY,
    RANGE,
    TF_MESSAGE,
    LaserScanRecord,
    LogMessage,
    OdometrySample,
    RangeRecord,
    StaticTransforms,
    Transform,
    detect_container,
    open_log,
    resolve_mounts,
)
from pipeline.logs.wire import fast_reader
from pipeline.logs.writer import CONTAINER_OF_FORMAT, FORMATS, LogWriter
from tests.helpers import (
    ACES,
    NAMES,
    SONARS,
    STEP_NS,
    cut,
    storage_file,
    write_recording,
)


def read_all(path: Path, **kwargs: object) -> list[LogMessage]:
    with open_log(path, **kwargs) as log:  # type: ignore[arg-type]
        return list(log.messages())


# ----------------------------------------------------------------------------- round trips


@pytest.fixture(scope="module")
def laser_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("laser")
    return {fmt: write_recording(root / NAMES[fmt], fmt) for fmt in FORMATS}


@pytest.fixture(scope="module")
def sonar_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("sonar")
    return {fmt: write_recording(root / NAMES[fmt], fmt, sensor="sonar") for fmt in FORMATS}


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_reads_back_the_same_records(fmt: str, laser_logs: dict[str, Path]) -> None:
    reference = read_all(laser_logs["mcap"])
    assert read_all(laser_logs[fmt]) == reference
    assert detect_container(laser_logs[fmt]) == CONTAINER_OF_FORMAT[fmt]


@pytest.mark.parametrize("fmt", FORMATS)
def test_sonar_recordings_read_back_the_same_in_every_format(fmt: str, sonar_logs: dict[str, Path]) -> None:
    assert read_all(sonar_logs[fmt]) == read_all(sonar_logs["mcap"])


def test_records_hold_what_was_written(laser_logs: dict[str, Path]) -> None:
    messages = read_all(laser_logs["ros1"])
    odometry = [m for m in messages if isinstance(m.record, OdometrySample)]
    scans = [m for m in messages if isinstance(m.record, LaserScanRecord)]
    assert [m.t_ns for m in odometry] == [1_000_000_000 + i * STEP_NS for i in range(100)]
    sample = odometry[10].record
    assert (sample.x_m, sample.y_m, sample.vx_mps, sample.wz_radps) == (0.1, 0.01, 0.2, 0.04)
    assert sample.yaw_rad == pytest.approx(0.02, abs=1e-12)
    assert (sample.frame_id, sample.child_frame_id) == ("odom", "base_link")
    assert len(scans) == 20
    scan = scans[1].record
    expected = (1.0 + np.abs(np.sin(np.arange(91) * 0.1 + 5))).astype(np.float32)
    expected[::17] = np.inf
    np.testing.assert_array_equal(scan.ranges_m, expected)
    assert scan.ranges_m.dtype == np.float32
    assert scan.angle_min_rad == pytest.approx(-math.pi / 2)
    assert scan.frame_id == "laser"


def test_messages_are_in_time_order_and_streamed(laser_logs: dict[str, Path]) -> None:
    with open_log(laser_logs["ros2"]) as log:
        stream = log.messages()
        assert iter(stream) is stream  # a generator, not a list
        times = [m.t_ns for m in stream]
        assert log.messages_read == len(times) == 100 + 20 + 1
    assert times == sorted(times)


def test_laser_is_found_by_type_and_reported(laser_logs: dict[str, Path]) -> None:
    with open_log(laser_logs["ros2db3"]) as log:
        assert log.selection.odometry == "/odom"
        assert log.selection.range_topics == ("/scan",)
        assert log.selection.sensor == "laser"
        assert log.selection.tf_static == "/tf_static"
        assert log.topics["/odom"].count == 100
        assert not log.truncated
        assert log.warnings == []


def test_sonar_mounts_come_from_tf_static(sonar_logs: dict[str, Path]) -> None:
    with open_log(sonar_logs["ros1"]) as log:
        assert log.selection.sensor == "sonar"
        assert log.selection.range_topics == tuple(sorted(f"/{f}" for f, *_ in SONARS))
        records = [m.record for m in log.messages()]
    transforms = [t for r in records if isinstance(r, StaticTransforms) for t in r.transforms]
    frames = {r.frame_id for r in records if isinstance(r, RangeRecord)}
    assert frames == {f for f, *_ in SONARS}
    mounts, warnings = resolve_mounts(frames, transforms)
    assert warnings == []
    by_frame = {m.frame_id: m for m in mounts}
    for frame, x_m, y_m, yaw_rad in SONARS:
        mount = by_frame[frame]
        assert (mount.x_m, mount.y_m, mount.source) == (pytest.approx(x_m), pytest.approx(y_m), "tf_static")
        assert mount.yaw_rad == pytest.approx(yaw_rad)


def test_mounts_compose_chains_and_assume_the_origin_otherwise() -> None:
    transforms = [
        Transform("base_footprint", "base_link", 0.0, 0.0, 0.0),
        Transform("base_link", "ring", 0.1, 0.0, math.pi / 2),
        Transform("ring", "sonar_a", 0.2, 0.0, 0.0),  # ring's +x is base_link's +y
        Transform("base_footprint", "bumper_sonar", 0.5, 0.0, math.pi),  # beside base_link
    ]
    mounts, warnings = resolve_mounts(["sonar_a", "bumper_sonar", "base_link", "mystery"], transforms)
    by_frame = {m.frame_id: m for m in mounts}
    a = by_frame["sonar_a"]
    assert (a.x_m, a.y_m, a.yaw_rad) == (pytest.approx(0.1), pytest.approx(0.2), pytest.approx(math.pi / 2))
    b = by_frame["bumper_sonar"]
    assert (b.x_m, b.y_m, abs(b.yaw_rad), b.source) == (pytest.approx(0.5), pytest.approx(0.0), pytest.approx(math.pi), "tf_static")
    assert by_frame["mystery"].source == "assumed"
    assert (by_frame["mystery"].x_m, by_frame["mystery"].yaw_rad) == (0.0, 0.0)
    assert by_frame["base_link"].source == "tf_static"
    assert warnings == ["no /tf_static transform base_link -> mystery, assumed at the origin facing forward"]


def test_later_ros2_distributions_with_range_variance_read_back(tmp_path: Path, sonar_logs: dict[str, Path]) -> None:
    reference = read_all(sonar_logs["mcap"])
    for fmt in ("mcap", "ros2db3"):
        path = write_recording(tmp_path / NAMES[fmt], fmt, sensor="sonar", distro="jazzy")
        assert read_all(path) == reference


# ----------------------------------------------------------------------------- times


def _ros2_bag_with_stamps(path: Path, stamps: list[tuple[int, int]]) -> Path:
    """A ROS 2 bag whose odometry header stamps differ from the log times: [(log_ns, stamp_ns)]."""
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    types = typestore.types
    with Bag2Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as bag:
        odom = bag.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=typestore)
        scan = bag.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=typestore)
        for log_ns, stamp_ns in stamps:
            header = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                frame_id="odom",
            )
            zero = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            message = types["nav_msgs/msg/Odometry"](
                header=header,
                child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](
                    pose=types["geometry_msgs/msg/Pose"](
                        position=types["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0),
                        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](
                    twist=types["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)
                ),
            )
            bag.write(odom, log_ns, typestore.serialize_cdr(message, "nav_msgs/msg/Odometry"))
            laser = types["sensor_msgs/msg/LaserScan"](
                header=header, angle_min=0.0, angle_max=0.0, angle_increment=0.1, time_increment=0.0,
                scan_time=0.0, range_min=0.1, range_max=5.0, ranges=np.ones(1, np.float32),
                intensities=np.zeros(0, np.float32),
            )  # fmt: skip
            bag.write(scan, log_ns, typestore.serialize_cdr(laser, "sensor_msgs/msg/LaserScan"))
    return path


def test_time_is_the_header_stamp_or_the_log_time_where_it_is_zero(tmp_path: Path) -> None:
    path = _ros2_bag_with_stamps(tmp_path / "stamps", [(5_000_000_000, 0), (6_000_000_000, 5_900_000_001)])
    times = [m.t_ns for m in read_all(path) if m.topic == "/odom"]
    assert times == [5_000_000_000, 5_900_000_001]
    assert all(isinstance(t, int) for t in times)


def test_stamps_going_back_in_time_are_dropped_and_reported(tmp_path: Path) -> None:
    path = _ros2_bag_with_stamps(tmp_path / "back", [(1_000, 3_000), (2_000, 2_500), (3_000, 4_000)])
    with open_log(path) as log:
        assert [m.t_ns for m in log.messages() if m.topic == "/odom"] == [3_000, 4_000]
    assert "dropped 1 of 3 messages on /odom: 1 with a stamp that repeats or goes back in time" in log.warnings


# ----------------------------------------------------------------------------- topic choice


def test_several_odometry_topics_pick_the_busiest_and_warn(tmp_path: Path) -> None:
    path = tmp_path / "two_odom.mcap"
    with LogWriter(path, "mcap") as log:
        for i in range(10):
            log.odometry(i, 1e-9 * i, 0, 0, 0, 0, topic="/wheel_odom")
            if i % 2:
                log.odometry(i, -1e-9 * i, 0, 0, 0, 0, topic="/odom")  # 1 m/s
        log.laser_scan(5, [1.0], 0.0, 0.1, 0.1, 5.0)
    with open_log(path) as log:
        assert log.selection.odometry == "/wheel_odom"
        assert any("several odometry topics" in w for w in log.warnings)
    with open_log(path, topics={"odometry": "/odom", "range": ["/scan"]}) as log:
        assert log.selection.odometry == "/odom"
        assert {m.topic for m in log.messages()} == {"/odom", "/scan"}
        assert log.warnings == []


def test_laser_wins_over_sonar_unless_overridden(tmp_path: Path) -> None:
    path = tmp_path / "both.bag"
    with LogWriter(path, "ros1") as log:
        log.odometry(1, 0, 0, 0, 0, 0)
        log.laser_scan(1, [1.0, 2.0], 0.0, 0.1, 0.1, 5.0)
        log.sonar_range(1, 1.0, "/sonar_0", "sonar_0", 0.1, 4.0, 0.5)
    with open_log(path) as log:
        assert (log.selection.sensor, log.selection.range_topics) == ("laser", ("/scan",))
        assert any("left out the sonar topics /sonar_0" in w for w in log.warnings)
    with open_log(path, topics={"range": "/sonar_0"}) as log:
        assert (log.selection.sensor, log.selection.range_topics) == ("sonar", ("/sonar_0",))


# ----------------------------------------------------------------------------- errors (CONTRACT §3)


def test_not_a_log_random_bytes(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "noise.mcap"
    path.write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(LogError, match=r"noise\.mcap: not a log"):
        open_log(path)


@pytest.mark.parametrize(
    ("name", "content"),
    [("notes.txt", b"just some text\n"), ("run.bag", b""), ("fake.mcap", b"\x89MCAP0\r\nshort")],
)
def test_not_a_log_files(tmp_path: Path, name: str, content: bytes) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(LogError, match=rf"^{tmp_path}/{name}: (not a log|no odometry)") as info:
        open_log(path)
    assert "\n" not in str(info.value)


def test_not_a_log_directory_and_missing_path(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogError, match=r"empty: not a log: a directory without metadata\.yaml"):
        open_log(tmp_path / "empty")
    with pytest.raises(LogError, match=r"nowhere\.mcap: no such file"):
        open_log(tmp_path / "nowhere.mcap")


def test_bag_storage_file_alone_is_refused(laser_logs: dict[str, Path]) -> None:
    with pytest.raises(LogError, match=r"\.db3: not a log by itself: give its ROS 2 bag directory"):
        open_log(storage_file(laser_logs["ros2db3"]))


@pytest.mark.parametrize("fmt", FORMATS)
def test_no_odometry(tmp_path: Path, fmt: str) -> None:
    path = write_recording(tmp_path / NAMES[fmt], fmt, odometry=False, steps=10)
    with pytest.raises(LogError, match=r"no odometry: no nav_msgs/msg/Odometry topic \(topics: .*/scan \["):
        open_log(path)


@pytest.mark.parametrize("fmt", FORMATS)
def test_no_range_data(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / NAMES[fmt]
    with LogWriter(path, fmt) as log:
        log.odometry(1, 0, 0, 0, 0, 0)
    with pytest.raises(LogError, match=r"no range data: no sensor_msgs/msg/LaserScan or sensor_msgs/msg/Range topic"):
        open_log(path)


@pytest.mark.parametrize(
    ("override", "error"),
    [
        ({"odometry": "/wheel_odom"}, r"topic override: no topic /wheel_odom in the log \(topics: /odom"),
        ({"range": ["/scan", "/sonar"]}, r"topic override: no topic /sonar"),
        ({"odometry": "/scan"}, r"topic override: /scan is sensor_msgs/msg/LaserScan, not nav_msgs/msg/Odometry"),
        ({"range": "/odom"}, r"topic override: /odom is nav_msgs/msg/Odometry, not sensor_msgs/msg/LaserScan or"),
        ({"sonar": "/x"}, r"topic override: unknown key\(s\) sonar"),
    ],
)
def test_bad_topic_overrides(laser_logs: dict[str, Path], override: dict[str, object], error: str) -> None:
    with pytest.raises(LogError, match=error):
        open_log(laser_logs["ros2"], topics=override)  # type: ignore[arg-type]


def test_override_mixing_laser_and_sonar_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "both.mcap"
    with LogWriter(path, "mcap") as log:
        log.odometry(1, 0, 0, 0, 0, 0)
        log.laser_scan(1, [1.0], 0.0, 0.1, 0.1, 5.0)
        log.sonar_range(1, 1.0, "/sonar", "sonar", 0.1, 4.0, 0.5)
    with pytest.raises(LogError, match="range topics mix laser and sonar"):
        open_log(path, topics={"range": ["/scan", "/sonar"]})


def test_mcap_that_is_not_ros2_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "json.mcap"
    with path.open("wb") as f:
        writer = McapWriter(f, compression=CompressionType.NONE)
        writer.start(profile="", library="test")
        for topic, msgtype in (("/odom", "nav_msgs/msg/Odometry"), ("/scan", "sensor_msgs/msg/LaserScan")):
            schema = writer.register_schema(msgtype, "jsonschema", b"{}")
            channel = writer.register_channel(topic, "json", schema)
            writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()
    with pytest.raises(LogError, match=r"json\.mcap: topic /odom is json/jsonschema; MCAP logs must be ROS 2"):
        open_log(path)


def test_an_undecodable_message_is_skipped_with_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "bad_message.mcap"
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with path.open("wb") as f:
        writer = McapWriter(f, compression=CompressionType.NONE)
        writer.start(profile="ros2", library="test")
        channels = {}
        for topic, msgtype in (("/odom", "nav_msgs/msg/Odometry"), ("/scan", "sensor_msgs/msg/LaserScan")):
            text, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            channels[topic] = writer.register_channel(topic, "cdr", writer.register_schema(msgtype, "ros2msg", text.encode()))
        writer.add_message(channels["/odom"], log_time=1, data=b"\x00\x01\x00\x00garbage", publish_time=1)
        writer.add_message(channels["/scan"], log_time=2, data=b"\x00\x01", publish_time=2)
        writer.finish()
    with open_log(path) as log:
        assert list(log.messages()) == []
    assert "1 messages on /odom could not be decoded, skipped" in log.warnings


# ----------------------------------------------------------------------------- cut logs


@pytest.fixture(scope="module")
def long_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Logs of about 4 MB, several 1 MiB chunks, so that a cut at 60 % leaves whole chunks."""
    root = tmp_path_factory.mktemp("long")
    return {fmt: write_recording(root / NAMES[fmt], fmt, steps=2500, beams=720) for fmt in FORMATS}


def _copy(source: Path, target: Path) -> Path:
    (shutil.copytree if source.is_dir() else shutil.copy)(source, target)
    return target


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_cut_log_yields_the_messages_before_the_cut(tmp_path: Path, fmt: str, long_logs: dict[str, Path]) -> None:
    full = read_all(long_logs[fmt])
    path = _copy(long_logs[fmt], tmp_path / NAMES[fmt])
    cut(path, 0.6)
    with open_log(path) as log:
        kept = list(log.messages())
        assert log.truncated
        assert any("cut" in w or "malformed" in w for w in log.warnings), log.warnings
    assert 0.3 * len(full) < len(kept) < len(full)
    assert kept == full[: len(kept)]


def test_a_ros1_bag_without_its_index_is_read_record_by_record(tmp_path: Path, long_logs: dict[str, Path]) -> None:
    path = _copy(long_logs["ros1"], tmp_path / "unindexed.bag")
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    index_pos = int.from_bytes(data[at : at + 8], "little")
    data[at : at + 8] = bytes(8)  # as a recorder that died before closing leaves it
    path.write_bytes(bytes(data[:index_pos]))
    with open_log(path) as log:
        assert list(log.messages()) == read_all(long_logs["ros1"])
        assert log.truncated
        assert any("no index" in w for w in log.warnings)


@pytest.mark.parametrize("fmt", ["ros2", "ros2db3"])
def test_a_ros2_bag_without_metadata_is_read_from_its_storage(tmp_path: Path, fmt: str, laser_logs: dict[str, Path]) -> None:
    path = _copy(laser_logs[fmt], tmp_path / NAMES[fmt])
    (path / "metadata.yaml").unlink()
    with open_log(path) as log:
        assert list(log.messages()) == read_all(laser_logs[fmt])
        assert log.truncated
        assert any("no metadata.yaml" in w for w in log.warnings)


def test_a_log_cut_before_any_message_says_so(tmp_path: Path, long_logs: dict[str, Path]) -> None:
    path = _copy(long_logs["mcap"], tmp_path / "early.mcap")
    cut(path, 0.05)
    with pytest.raises(LogError, match=r"early\.mcap: no odometry: .*\[early\.mcap: cut at byte"):
        open_log(path)


# ----------------------------------------------------------------------------- fast readers


def _odd_recording(path: Path, fmt: str, distro: str | None = None) -> Path:
    """Messages that exercise the readers: empty and non-ASCII frames, scans of 0 to 91
    beams with NaN and inf, sonars (with Range.variance from Jazzy on)."""
    with LogWriter(path, fmt, distro=distro) as log:
        for i in range(12):
            t_ns = 10**9 + i * 10**7 + 7
            frame = ["odom", "", "odöm_✓"][i % 3]
            log.odometry(t_ns, 0.1 * i, -0.2 * i, 0.7 * i - 3.0, 0.5, -0.25, frame_id=frame, child_frame_id=frame[::-1])
            ranges = np.linspace(0.1, 9.0, [0, 1, 2, 91][i % 4], dtype=np.float32)
            if len(ranges) > 1:
                ranges[:2] = [np.nan, np.inf]
            log.laser_scan(t_ns, ranges, -1.5 + i, 0.01 * i, 0.05, 8.0, frame_id=["laser", "", "läser"][i % 3])
            log.sonar_range(t_ns, 0.1 * i, "/sonar", ["sonar", "", "sönar"][i % 3], 0.02, 4.0, 0.5)
    return path


def _same_row(fast: tuple[object, ...], decoded: tuple[object, ...] | None) -> bool:
    """Field by field, of one type, NaN equal to NaN, a float32 array equal to a sequence of its values."""
    return decoded is not None and len(fast) == len(decoded) and all(map(_same_field, fast, decoded))


def _same_field(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray):
        return a.dtype == np.float32 and np.array_equal(a, np.asarray(b, dtype=np.float32), equal_nan=True)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return type(a) is type(b) and a == b


def _variants(data: bytes, rng: np.random.Generator) -> list[bytes]:
    """Damaged copies: every cut, padding and garbage at the end, single bytes changed."""
    out = [data[:k] for k in range(len(data))]
    out += [data + bytes(n) for n in range(1, 9)] + [data + rng.bytes(n) for n in range(1, 9)]
    for at in rng.integers(0, len(data), 60):
        changed = bytearray(data)
        changed[at] = int(rng.integers(0, 256))
        out.append(bytes(changed))
    for at in range(0, min(len(data), 40)):  # the header and the first string, each byte a NUL and 0xff
        for value in (0, 0xFF):
            changed = bytearray(data)
            changed[at] = value
            out.append(bytes(changed))
    return out


def _library_row(decode: Callable[[bytes], Any], msgtype: str, data: bytes) -> tuple[object, ...] | None:
    try:
        return row_of(msgtype, decode(data))
    except Exception:  # noqa: BLE001 - whatever the library refuses
        return None


@pytest.mark.parametrize(("fmt", "distro"), [("ros2", None), ("ros2", "jazzy"), ("ros1", None)])
def test_fast_readers_read_what_the_libraries_decode_and_decline_the_rest(
    tmp_path: Path, fmt: str, distro: str | None, rng: np.random.Generator
) -> None:
    path = _odd_recording(tmp_path / NAMES[fmt], fmt, distro)
    encoding = "cdr" if fmt == "ros2" else "ros1"
    accepted = declined = 0
    with AnyReader([path]) as reader:  # its decoders work while it is open
        decoders = {
            c.msgtype: [lambda data, t=c.msgtype: reader.deserialize(data, t)] for c in reader.connections
        }
        if encoding == "cdr":  # plain MCAP logs are decoded by mcap_ros2
            for msgtype, found in decoders.items():
                text, _ = reader.typestore.generate_msgdef(msgtype, ros_version=2)
                schema = Schema(id=1, name=msgtype, encoding="ros2msg", data=text.encode())
                found.append(DecoderFactory().decoder_for("cdr", schema))  # type: ignore[arg-type]
        fast = {t: fast_reader(t, encoding, reader.typestore.fielddefs) for t in (ODOMETRY, LASER_SCAN, RANGE)}
        assert all(fast.values())
        raw = [(c.msgtype, bytes(data)) for c, _, data in reader.messages() if c.msgtype in fast]
        for msgtype, data in raw:
            read = fast[msgtype]
            assert read is not None
            row = read(data)
            assert row is not None
            assert all(_same_row(row, _library_row(decode, msgtype, data)) for decode in decoders[msgtype])
            for damaged in _variants(data, rng):
                row = read(damaged)
                if row is None:
                    declined += 1
                    continue
                accepted += 1
                for decode in decoders[msgtype]:
                    decoded = _library_row(decode, msgtype, damaged)
                    assert decoded is not None and _same_row(row, decoded), (msgtype, damaged.hex())
    assert accepted and declined
    print(f"{len(raw)} messages; damaged copies: {accepted} read fast (as decoded), {declined} left to the library")


def test_fast_readers_only_for_the_standard_definitions() -> None:
    humble, noetic = get_typestore(Stores.ROS2_HUMBLE), get_typestore(Stores.ROS1_NOETIC)
    assert fast_reader(ODOMETRY, "cdr", humble.fielddefs) is not None
    assert fast_reader(ODOMETRY, "ros1", humble.fielddefs) is None  # a ROS 1 header has seq
    assert fast_reader(ODOMETRY, "cdr", noetic.fielddefs) is None
    assert fast_reader(TF_MESSAGE, "cdr", humble.fielddefs) is None  # rare: always decoded
    text, _ = humble.generate_msgdef(ODOMETRY, ros_version=2)
    assert fast_reader(ODOMETRY, "cdr", get_types_from_msg(text, ODOMETRY)) is not None
    own = text.replace("string child_frame_id", "string child_frame_id\nuint8 quality", 1)
    assert own != text
    assert fast_reader(ODOMETRY, "cdr", get_types_from_msg(own, ODOMETRY)) is None
    assert fast_reader(ODOMETRY, "cdr", {}) is None


@pytest.mark.parametrize("fmt", FORMATS)
def test_records_are_the_same_when_the_libraries_decode_every_message(
    tmp_path: Path, fmt: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _odd_recording(tmp_path / NAMES[fmt], fmt)
    fast = {kind: read_all(path, topics={"range": kind}) for kind in ("/scan", "/sonar")}
    asked: list[str] = []
    monkeypatch.setattr(logsource, "fast_reader", lambda msgtype, *_: asked.append(msgtype))  # always None
    for kind, records in fast.items():
        assert read_all(path, topics={"range": kind}) == records
        # odometry and sonars all; the scans of 0 beams and of [NaN, inf] are dropped (physics)
        assert len(records) == {"/scan": 12 + 6, "/sonar": 12 + 12}[kind]
    assert set(asked) == {ODOMETRY, LASER_SCAN, RANGE}


# ----------------------------------------------------------------------------- writer


def test_writer_failure_leaves_the_previous_log_untouched(tmp_path: Path) -> None:
    path = write_recording(tmp_path / "run.mcap", "mcap", steps=10)
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="simulator crashed"), LogWriter(path, "mcap") as log:
        log.odometry(1, 0, 0, 0, 0, 0)
        raise RuntimeError("simulator crashed")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


@pytest.mark.parametrize("fmt", ["ros2", "ros2db3", "ros1"])
def test_writer_replaces_a_previous_log_whole(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / "run"
    write_recording(path, "mcap", steps=10)  # a file where a directory (or file) will go
    write_recording(path, fmt, steps=20)
    write_recording(path, fmt, steps=30)
    assert detect_container(path) == CONTAINER_OF_FORMAT[fmt]
    assert sum(isinstance(m.record, OdometrySample) for m in read_all(path)) == 30
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_writer_refuses_misuse(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="unknown log format 'zip'"):
        LogWriter(tmp_path / "x", "zip")
    with pytest.raises(LogError, match="unknown ROS 2 distribution 'rolling-stones'"):
        LogWriter(tmp_path / "x", "mcap", distro="rolling-stones")
    with pytest.raises(LogError, match="not open"):
        LogWriter(tmp_path / "x.mcap", "mcap").odometry(0, 0, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="topic /odom is nav_msgs/msg/Odometry"), LogWriter(tmp_path / "y.mcap", "mcap") as log:
        log.odometry(0, 0, 0, 0, 0, 0)
        log.laser_scan(0, [1.0], 0, 0.1, 0.1, 5.0, topic="/odom")
    with pytest.raises(ValueError, match="t_ns must be >= 0"), LogWriter(tmp_path / "z.mcap", "mcap") as log:
        log.odometry(-1, 0, 0, 0, 0, 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- the real log


def test_the_real_aces_log() -> None:
    bag = ACES / "bag"
    if not bag.is_dir():
        pytest.skip(f"{bag} is not here")
    with open_log(bag) as log:
        counts = {"odometry": 0, "scans": 0}
        for message in log.messages():
            counts["odometry" if isinstance(message.record, OdometrySample) else "scans"] += 1
        assert log.container == "ros2-mcap"
        assert log.selection.tf_static is None
        assert not log.truncated
    assert counts == {"odometry": 7374, "scans": 440}
