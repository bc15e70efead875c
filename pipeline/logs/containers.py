"""Which container a log is, and the source that reads it: rosbags first, our own readers after.

`detect_container` goes by bytes, not names: the magic of a file, or a directory's
metadata.yaml (its storage identifier) or storage files. `open_source` detects it too (one
reading of metadata.yaml serves both) and picks the backend, in order of preference:

| container   | first                         | when that cannot open the log                |
|-------------|-------------------------------|----------------------------------------------|
| `mcap`      | `mcapsource.McapSource`       | (it reads cut files itself)                  |
| `ros1`      | `rosbagsource.RosbagsSource`  | `ros1bag.Ros1ScanSource`, record by record   |
| `ros2-mcap` | `rosbagsource.RosbagsSource`  | `mcapsource.McapSource` on its storage files |
| `ros2-db3`  | `rosbagsource.RosbagsSource`  | `db3recovery.Db3Source` on its storage files |

A bag without metadata.yaml (the recording did not finish) goes straight to its storage.
Every problem is a one-line `LogError` naming the file.
"""

from __future__ import annotations

import stat
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML, YAMLError

from pipeline.logs.db3_recovery import Db3Source, note_short_db3
from pipeline.errors import LogError
from pipeline.logs.source import Notes, Source, one_line
from pipeline.logs.types import BAG_METADATA, MCAP_MAGIC, ROS1_MAGIC, ROS2_STORES, SQLITE_MAGIC
from pipeline.logs.mcap_reader import McapSource
from pipeline.logs.ros1_recovery import Ros1ScanSource
from pipeline.logs.rosbags_reader import RosbagsSource

__all__ = ["detect_container", "open_source"]


def detect_container(path: Path | str) -> str:
    """Which container a path is (one of `CONTAINERS`), from its bytes; LogError if none."""
    return _detect(Path(path))[0]


def _detect(path: Path) -> tuple[str, dict[str, Any] | None]:
    """The container of `path` and, for a ROS 2 bag directory, its metadata (None if it has none)."""
    if not path.exists():
        msg = f"{path}: no such file or directory"
        raise LogError(msg)
    if path.is_dir():
        _refuse_special(path.iterdir())
        meta = _read_metadata(path)
        return _directory_container(path, meta), meta
    _refuse_special([path])
    return _file_container(path), None


def _refuse_special(paths: Iterable[Path]) -> None:
    """LogError for a path that is neither a regular file nor a directory (a FIFO, a socket,
    a device): reading one would block or never end, so it is never opened."""
    for path in paths:
        if not (path.is_file() or path.is_dir()):
            kind = _special_kind(path)
            msg = f"{path}: not a log: {kind}, not a regular file or a directory"
            raise LogError(msg)


def _special_kind(path: Path) -> str:
    mode = path.lstat().st_mode if path.exists() or path.is_symlink() else 0
    if stat.S_ISLNK(mode):
        return "a dangling symbolic link"
    kinds = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))
    return next((name for test, name in kinds if test(mode)), "a special file")


def _file_container(path: Path) -> str:
    try:
        with path.open("rb") as f:
            magic = f.read(16)
    except OSError as err:
        msg = f"{path}: cannot read: {err.strerror}"
        raise LogError(msg) from err
    if magic.startswith(MCAP_MAGIC):
        return "mcap"
    if magic.startswith(ROS1_MAGIC):
        return "ros1"
    if magic.startswith(SQLITE_MAGIC) or path.name == BAG_METADATA:
        msg = f"{path}: not a log by itself: give its ROS 2 bag directory ({path.parent})"
        raise LogError(msg)
    what = "an empty file" if not magic else "neither MCAP, a ROS 1 bag nor a ROS 2 bag directory"
    msg = f"{path}: not a log: {what}"
    raise LogError(msg)


def _directory_container(path: Path, meta: Mapping[str, Any] | None) -> str:
    if meta is not None:
        storage = str(meta.get("storage_identifier", ""))
        if storage in ("mcap", "sqlite3"):
            return "ros2-mcap" if storage == "mcap" else "ros2-db3"
        msg = f"{path}: not a log: unknown ROS 2 bag storage {storage!r} (mcap or sqlite3)"
        raise LogError(msg)
    if any(path.glob("*.mcap")):
        return "ros2-mcap"
    if any(path.glob("*.db3")):
        return "ros2-db3"
    msg = f"{path}: not a log: a directory without {BAG_METADATA}, .mcap or .db3 files"
    raise LogError(msg)


def _read_metadata(path: Path) -> dict[str, Any] | None:
    """The `rosbag2_bagfile_information` of a bag directory, or None if it has no metadata.yaml."""
    meta_path = path / BAG_METADATA
    if not meta_path.is_file():
        return None
    try:
        doc = YAML(typ="safe").load(meta_path.read_text())
    except (OSError, YAMLError, UnicodeDecodeError) as err:
        msg = f"{meta_path}: not a log: unreadable {BAG_METADATA} ({one_line(err)})"
        raise LogError(msg) from err
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        msg = f"{meta_path}: not a log: no rosbag2_bagfile_information"
        raise LogError(msg)
    return info


def open_source(path: Path, notes: Notes) -> Source:
    """The source that reads `path`, of the container `detect_container` finds.

    Raises LogError or OSError; what was odd about the log so far is in `notes`.
    """
    container, meta = _detect(path)
    if container == "mcap":
        return McapSource([path], "mcap", notes)
    if container == "ros1":
        return _open_ros1(path, notes)
    return _open_ros2(path, container, meta, notes)


def _open_ros1(path: Path, notes: Notes) -> Source:
    if path.suffix == ".bag":  # AnyReader tells ROS 1 from ROS 2 by this suffix
        try:
            return RosbagsSource(path, "ros1", notes, get_typestore(Stores.ROS1_NOETIC))
        except Exception as err:  # noqa: BLE001 - whatever rosbags cannot open, we read ourselves
            notes.warnings.append(f"{path.name}: rosbags cannot open it ({one_line(err)})")
    return Ros1ScanSource(path, notes)


def _open_ros2(path: Path, container: str, meta: Mapping[str, Any] | None, notes: Notes) -> Source:
    typestore = _distro_typestore(meta)
    if container == "ros2-db3":
        note_short_db3(_storage_files(path, meta, ".db3"), notes)
    if meta is not None:
        try:
            return RosbagsSource(path, container, notes, typestore)
        except Exception as err:  # noqa: BLE001 - whatever rosbags cannot open, we read ourselves
            if not notes.truncated:  # else the cut explains it
                notes.warnings.append(f"{path.name}: rosbags cannot open it ({one_line(err)}), read its storage directly")
        if meta.get("compression_mode"):
            msg = f"{path}: cannot read a damaged compressed ROS 2 bag"
            raise LogError(msg)
    else:
        notes.cut(f"{path.name}: no {BAG_METADATA} (the recording did not finish)")
    files = _storage_files(path, meta, ".mcap" if container == "ros2-mcap" else ".db3")
    if container == "ros2-mcap":
        return McapSource(files, container, notes)
    return Db3Source(files, notes, _metadata_counts(meta), typestore)


def _storage_files(path: Path, meta: Mapping[str, Any] | None, suffix: str) -> list[Path]:
    names = meta.get("relative_file_paths") if meta else None
    files = [path / str(n) for n in names] if names else sorted(path.glob(f"*{suffix}"))
    missing = [f.name for f in files if not f.is_file()]
    if missing or not files:
        msg = f"{path}: storage file(s) missing: {', '.join(missing) or '*' + suffix}"
        raise LogError(msg)
    return files


def _distro_typestore(meta: Mapping[str, Any] | None) -> Typestore:
    """Types for bags that carry no definitions (ROS 2 before Iron): the bag's distribution's."""
    distro = str(meta.get("ros_distro", "")) if meta else ""
    return get_typestore(ROS2_STORES.get(distro.lower(), Stores.ROS2_HUMBLE))


def _metadata_counts(meta: Mapping[str, Any] | None) -> dict[str, int] | None:
    if not meta:
        return None
    counts: dict[str, int] = {}
    for entry in meta.get("topics_with_message_count") or ():
        name = entry.get("topic_metadata", {}).get("name")
        if name:
            counts[name] = int(entry.get("message_count", 0))
    return counts
