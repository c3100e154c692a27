"""Every docstring example in the installed package runs and prints what it says.

The modules are found by walking the package (subpackages such as vtex.viz included), so a new
module is collected without being listed here. Every public module must hold at least one
example; private ones (a name part with a leading underscore: vtex._io, vtex.viz._base, the
compiled vtex._core) are plumbing, not API: their examples run if they have any, none is
required.
"""

import doctest
import importlib
import pkgutil

import numpy as np
import pytest

import vtex

MODULES = sorted(m.name for m in pkgutil.walk_packages(vtex.__path__, "vtex."))

def _private(name: str) -> bool:
    return any(part.startswith("_") for part in name.split("."))


def test_the_walk_finds_the_package():
    assert {"vtex.deform", "vtex.viz", "vtex.viz.rays", "vtex.crosscheck"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    if name == "vtex.viz" or name.startswith("vtex.viz."):
        pytest.importorskip("pyvista")  # an optional dependency (vtex[viz])
    if name == "vtex.crosscheck":
        pytest.importorskip("pyvista", reason="Shell.bake needs pyvista (vtex[test])")
        pytest.importorskip("mitsuba", reason="the cross-check renders with Mitsuba 3 (vtex[test])")
    module = importlib.import_module(name)
    result = doctest.testmod(module, extraglobs={"np": np}, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    if not _private(name):
        assert result.attempted > 0, f"{name} has no docstring example"
    assert result.failed == 0
