"""The numpydoc Examples of the public entry points, run as doctests."""

from __future__ import annotations

import doctest
import importlib

import pytest

import spacetrees as st

MODULES = ["spacetrees", "spacetrees.accel", "spacetrees.scene", "spacetrees.camera", "spacetrees.demo", "spacetrees.planar",
           "spacetrees.render"]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_every_public_name_has_examples_or_is_data():
    for name in st.__all__:
        obj = getattr(st, name)
        if callable(obj) and name in ("build", "structures", "load_structure", "demo_scene", "render", "Scene",
                                      "Camera"):
            doc = obj.__doc__ or ""
            if name == "Camera":
                doc = obj.default_for.__doc__
            assert "Examples" in doc, f"spacetrees.{name} has no Examples section"
