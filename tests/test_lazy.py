"""The packages' entry points, imported on first use: each resolves to its home module's
object, an unknown name is an AttributeError, and `dir` lists them before any is loaded."""

from __future__ import annotations

import importlib

import pytest

PACKAGES = ("pipeline.fleet", "pipeline.learn", "pipeline.logs", "pipeline.results")


@pytest.mark.parametrize("package", PACKAGES)
def test_every_named_entry_point_resolves_to_its_home(package: str) -> None:
    module = importlib.import_module(package)
    for name in module.__all__:
        assert name in dir(module)
        value = getattr(module, name)
        if callable(value) and value.__module__.startswith(package):  # defined there, not re-exported
            assert getattr(importlib.import_module(value.__module__), name) is value


@pytest.mark.parametrize("package", PACKAGES)
def test_an_unknown_name_is_an_attribute_error(package: str) -> None:
    with pytest.raises(AttributeError, match=f"module '{package}' has no attribute 'no_such_thing'"):
        importlib.import_module(package).no_such_thing  # noqa: B018
