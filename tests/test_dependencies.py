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


def test_make_test_bootstraps_the_venv_from_python3_and_says_so(tmp_path):
    import shutil
    import subprocess

    import pytest

    if shutil.which("make") is None:
        pytest.skip("no make here")
    venv = tmp_path / "venv"
    plan = subprocess.run(
        ["make", "-n", "-s", f"VENV={venv}", "test", "lint"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    first = next(i for i, line in enumerate(plan) if "pip install" in line)
    assert plan[0].startswith("python3 -m venv") or "installing growbw" in plan[0]
    assert any("installing growbw" in line for line in plan[:first])  # a line before the long silence
    assert "-c requirements.lock" in plan[first] and ".[test,lint]" in plan[first]
    assert any(line.endswith("pytest -q") or "pytest -q" in line for line in plan)
    assert [line.split("/")[-1] for line in plan if "lint-imports" in line or "ruff" in line or "mypy" in line][-3:] == [
        "lint-imports", "ruff check .", "mypy pipeline stages"
    ]
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert "make test" in ci and "make lint" in ci
