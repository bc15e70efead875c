"""Shared fixtures: tiny maps written to tmp_path, the example building, the ACES data."""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from pipeline.model.topomap import TopoMap, parse_map

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SHARED = ROOT.parent / "shared"
ACES = SHARED / "data" / "real" / "aces"


def tiny_map(lengths: tuple[int, ...] = (2,), openings: bool = True) -> TopoMap:
    """A straight hallway of len(lengths) corridors, east to west, a door at its first node."""
    nodes = {f"J{i}": {} for i in range(len(lengths) + 1)}
    if openings:
        nodes["J0"] = {"openings": ["N"]}
    corridors = {
        f"c{i}": {"from": f"J{i}", "to": f"J{i + 1}", "heading": "E"} for i in range(len(lengths))
    }
    return parse_map({"name": "tiny", "nodes": nodes, "corridors": corridors}, source="tiny.yaml")


@pytest.fixture(scope="session", autouse=True)
def private_catalog(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Runs learned in tests register in a catalog of their own, not data/derived's."""
    path = tmp_path_factory.mktemp("catalog") / "growbw.duckdb"
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("GROWBW_CATALOG", str(path))
        yield path


@pytest.fixture
def rng(request: pytest.FixtureRequest) -> np.random.Generator:
    """A seeded generator; the seed is printed so a failure can be replayed."""
    seed = zlib.crc32(request.node.name.encode())
    print(f"seed {seed}")
    return np.random.default_rng(seed)


@pytest.fixture(scope="session")
def koenig96() -> TopoMap:
    from pipeline.model.topomap import load_map

    return load_map(EXAMPLES / "koenig96" / "map.yaml")


@pytest.fixture(scope="session")
def koenig96_truth(koenig96: TopoMap) -> dict[str, int]:
    from pipeline.model.truth import load_truth

    return load_truth(EXAMPLES / "koenig96" / "truth.csv", koenig96)
