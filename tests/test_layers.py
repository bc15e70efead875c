"""The layers of the layout (README, How it works) as import-linter checks them (`make lint`):
every part of `pipeline/` is in exactly one layer, so a new part cannot escape the check."""

from __future__ import annotations

import tomllib

from tests.helpers import ROOT


def contracts() -> list[dict]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


def test_every_part_of_the_library_is_in_one_layer():
    (layers,) = [c for c in contracts() if c["type"] == "layers"]
    named = [m.strip(" ()") for row in layers["layers"] for m in row.split("|")]
    parts = {
        f"pipeline.{p.stem if p.is_file() else p.name}"
        for p in (ROOT / "pipeline").iterdir()
        if (p.is_dir() and (p / "__init__.py").exists()) or (p.suffix == ".py" and p.stem != "__init__")
    }
    assert layers["layers"][0] == "stages"
    assert len(named) == len(set(named))
    assert parts <= set(named), sorted(parts - set(named))


def test_no_library_module_may_import_a_stage():
    forbidden = [c for c in contracts() if c["type"] == "forbidden"]
    assert any(c["source_modules"] == ["pipeline"] and c["forbidden_modules"] == ["stages"] for c in forbidden)
