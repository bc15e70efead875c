"""Ground-truth corridor lengths (CONTRACT section 2): CSV `corridor,length_m`, whole metres.

Only the simulators and `evaluate` read it; nothing that learns may see it.
"""

from __future__ import annotations

import csv
from pathlib import Path

from pipeline.errors import TruthError
from pipeline.model.topomap import TopoMap

__all__ = ["load_truth"]


def load_truth(path: Path | str, topomap: TopoMap | None = None) -> dict[str, int]:
    """Read a truth file; with a map, check it names exactly the map's corridors and keeps
    its equality groups and hard bounds."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            rows = [(reader.line_num, r) for r in reader if r and any(cell.strip() for cell in r)]
    except FileNotFoundError:
        raise TruthError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise TruthError(f"{path}: cannot read: {err}") from err
    if not rows or [c.strip() for c in rows[0][1]] != ["corridor", "length_m"]:
        raise TruthError(f"{path}: line {rows[0][0] if rows else 1}: expected the header 'corridor,length_m'")
    truth: dict[str, int] = {}
    for line, row in rows[1:]:
        if len(row) != 2:
            raise TruthError(f"{path}: line {line}: expected 2 fields, got {len(row)}")
        name, value = row[0].strip(), row[1].strip()
        try:
            length = int(value)
        except ValueError:
            raise TruthError(f"{path}: line {line}: length_m {value!r} is not a whole number") from None
        if length < 1:
            raise TruthError(f"{path}: line {line}: length_m {length} must be at least 1")
        if name in truth:
            raise TruthError(f"{path}: line {line}: corridor {name!r} is listed twice")
        truth[name] = length
    if topomap is not None:
        _check_against_map(path, truth, topomap)
    return truth


def _check_against_map(path: Path, truth: dict[str, int], topomap: TopoMap) -> None:
    unknown = [c for c in truth if c not in topomap.corridors]
    if unknown:
        raise TruthError(f"{path}: corridor {unknown[0]!r} is not in map {topomap.source}")
    missing = [c for c in topomap.corridors if c not in truth]
    if missing:
        raise TruthError(f"{path}: no length for corridor {missing[0]!r} of map {topomap.source}")
    for group in topomap.groups:
        lengths = {truth[c] for c in group.corridors}
        if len(lengths) > 1:
            detail = ", ".join(f"{c}={truth[c]}" for c in group.corridors)
            raise TruthError(f"{path}: equal_length group {group.name} has unequal lengths ({detail})")
        length = lengths.pop()
        if (group.min_m is not None and length < group.min_m) or (
            group.max_m is not None and length > group.max_m
        ):
            raise TruthError(
                f"{path}: corridor {group.corridors[0]} length {length} is outside its map "
                f"bounds [{group.min_m}, {group.max_m}]"
            )
