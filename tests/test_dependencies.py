"""pyproject.toml gives version ranges, requirements.lock the exact versions installed with
`-c requirements.lock`: every range must admit its pin, and every import be declared."""

from __future__ import annotations

import tomllib

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from tests.helpers import ROOT


def pins() -> dict[str, str]:
    out = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            out[canonicalize_name(name)] = version.strip()
    return out


def requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = [r for group in project["optional-dependencies"].values() for r in group]
    return [Requirement(r) for r in [*project["dependencies"], *extras]]


def test_every_range_admits_its_pin():
    locked = pins()
    for req in requirements():
        name = canonicalize_name(req.name)
        assert name in locked, f"{req.name} is not pinned in requirements.lock"
        assert req.specifier.contains(locked[name]), f"{req} does not admit the pinned {locked[name]}"
        if name != "ruff":  # a linter is pinned exactly: a new release adds rules
            assert not str(req.specifier).startswith("=="), f"{req}: give a range, the lock pins"


def test_imported_packages_are_declared():
    declared = {canonicalize_name(r.name) for r in requirements()}
    for name in ("lz4", "numpy", "pyarrow", "duckdb", "rosbags", "mcap", "typer", "numba", "jsonschema"):
        assert name in declared, name
