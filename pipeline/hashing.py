"""Content hashes: a log, a table or a run is identified by what it contains, not its name."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

__all__ = ["file_digest", "tree_files", "tree_digest", "tree_stat", "digest_strings"]

def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes, streamed (hex, 64 characters)."""
    with Path(path).open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def tree_files(path: Path) -> list[Path]:
    """A regular file, or a directory's regular files (a ROS 2 bag), sorted; none if it is
    not there or is neither (a FIFO or a device would block or never end when read)."""
    path = Path(path)
    if path.is_file():
        return [path]
    return sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else []


def tree_digest(path: Path) -> str:
    """SHA-256 of a file, or of a directory's regular files (names and contents, sorted);
    of a special file (a FIFO), its name only: it is never opened."""
    path = Path(path)
    if path.is_file():
        return file_digest(path)
    if not path.is_dir():
        return digest_strings(["not a regular file or directory", str(path)])
    h = hashlib.sha256()
    for child in tree_files(path):
        h.update(str(child.relative_to(path)).encode())
        h.update(bytes.fromhex(file_digest(child)))
    return h.hexdigest()


def tree_stat(path: Path) -> str:
    """A cheap fingerprint of a file or directory: names, sizes and modification times.
    When it is unchanged the content is taken to be (as make and rsync do), so that a
    fleet's old logs are not read again every night to learn that they are old."""
    path = Path(path)
    parts = []
    for f in tree_files(path):
        st = f.stat()
        parts += [str(f.relative_to(path)) if f != path else "", str(st.st_size), str(st.st_mtime_ns)]
    return digest_strings(parts)


def digest_strings(parts: Iterable[str]) -> str:
    """SHA-256 of a sequence of strings, each length-prefixed so that joins cannot collide."""
    h = hashlib.sha256()
    for part in parts:
        data = part.encode()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()
