"""Shared fixtures: tiny maps written to tmp_path, the example building, the ACES data."""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from pipeline.model.topomap import TopoMap
from tests.helpers import EXAMPLES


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
