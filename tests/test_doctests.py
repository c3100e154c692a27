"""Every docstring example in the installed package runs and prints what it says."""

import doctest
import importlib

import numpy as np
import pytest

MODULES = ["vtex.deform", "vtex.implicit", "vtex.texel", "vtex._parts", "vtex.shell", "vtex.explicit", "vtex.scene", "vtex.render", "vtex.image", "vtex.demo",
           "vtex.author", "vtex.library", "vtex.surfaces", "vtex.mapping", "vtex.scenefile",
           "vtex.shading", "vtex.viz", "vtex.crosscheck", "vtex.antialias"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    if name == "vtex.viz":
        pytest.importorskip("pyvista")  # an optional dependency (vtex[viz])
    if name == "vtex.crosscheck":
        pytest.importorskip("pyvista", reason="Shell.bake needs pyvista (vtex[test])")
        pytest.importorskip("mitsuba", reason="the cross-check renders with Mitsuba 3 (vtex[test])")
    module = importlib.import_module(name)
    result = doctest.testmod(module, extraglobs={"np": np}, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no docstring example"
    assert result.failed == 0
