"""The package's house rules, read from its source: dependencies run one way (no import
circle, function-level imports included), private names stay in their module (but for the one
boundary module, vtex._pack), and every module's ``__all__`` lists what it defines and what the
docs cite of it."""

from __future__ import annotations

import ast
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import vtex

PACKAGE = Path(vtex.__file__).parent
ROOT = Path(__file__).resolve().parent.parent
BOUNDARY = "vtex._pack"  # the one module that may import other modules' private names


def _modules() -> dict[str, Path]:
    """Every module of the package (source files), by dotted name."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _package(name: str, path: Path) -> str:
    """The package a module's relative imports start from."""
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def _base(package: str, node: ast.ImportFrom) -> str:
    """The module a ``from ... import`` names, relative imports resolved against `package`."""
    if not node.level:
        return node.module or ""
    parts = package.split(".")[:len(package.split(".")) - node.level + 1]
    return ".".join(parts + ([node.module] if node.module else []))


def _imports(name: str, path: Path):
    """(imported vtex module, imported name or None, line) of every import in a module, at any
    depth (function bodies too)."""
    tree = ast.parse(path.read_text(), str(path))
    package = _package(name, path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            module = _base(package, node)
            if module == "vtex" or module.startswith("vtex."):
                for alias in node.names:
                    sub = f"{module}.{alias.name}"
                    yield (sub, None, node.lineno) if sub in MODULES or alias.name == "_core" else \
                        (module, alias.name, node.lineno)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "vtex" or alias.name.startswith("vtex."):
                    yield alias.name, None, node.lineno


def _graph() -> dict[str, set[str]]:
    """Module -> the vtex modules it imports. A package's ``__init__`` is its facade: importing
    from it counts as importing the package (which a module inside it must not do)."""
    return {name: {m for m, _, _ in _imports(name, path) if m != name} for name, path in MODULES.items()}


def test_no_module_imports_the_package_facade():
    """Inside the package, import the module you need (``from .scene import Scene``), not
    ``vtex`` itself: the facade imports every module, so it would close a circle."""
    found = [f"{name} line {line}" for name, path in MODULES.items() if name != "vtex"
             for m, _, line in _imports(name, path) if m == "vtex"]
    assert not found, f"modules importing the vtex package itself: {found}"


def test_no_import_circle():
    graph = {n: {m for m in deps if m != "vtex" and m in MODULES} for n, deps in _graph().items() if n != "vtex"}
    # Packages are entered through their __init__: a submodule imported from its package's
    # __init__ is the package's own business, not a circle.
    state, path, circles = {}, [], []

    def visit(n):
        state[n] = "open"
        path.append(n)
        for m in sorted(graph.get(n, ())):
            if m.startswith(n + ".") or n.startswith(m + "."):
                continue
            if state.get(m) == "open":
                circles.append(path[path.index(m):] + [m])
            elif m not in state:
                visit(m)
        path.pop()
        state[n] = "done"

    for n in sorted(graph):
        if n not in state:
            visit(n)
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def _private(what: str | None) -> bool:
    return bool(what) and what.startswith("_") and not what.startswith("__")


def _related(a: str, b: str) -> bool:
    """A package and its own modules may share private names."""
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def _private_reaches(name: str, path: Path):
    """``from .x import _name``, and ``x._name`` on a vtex module imported as ``x``."""
    for m, what, line in _imports(name, path):
        if _private(what) and not _related(m, name):
            yield f"{name} line {line}: {m}.{what}"
    tree = ast.parse(path.read_text())
    aliases = {}  # local name -> vtex module it is bound to
    package = _package(name, path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = _base(package, node)
            for alias in node.names:
                if f"{base}.{alias.name}" in MODULES:
                    aliases[alias.asname or alias.name] = f"{base}.{alias.name}"
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and _private(node.attr) and not _related(aliases[node.value.id], name)):
            yield f"{name} line {node.lineno}: {aliases[node.value.id]}.{node.attr}"


def test_private_names_stay_in_their_module():
    found = [reach for name, path in MODULES.items() if name != BOUNDARY for reach in _private_reaches(name, path)]
    assert not found, f"reaches into another module's private names (make them public in their one home): {found}"


def _public_modules():
    for info in pkgutil.walk_packages(vtex.__path__, "vtex."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            yield info.name


def _defined(module) -> set[str]:
    """The public functions, classes and UPPER_CASE constants a module defines itself."""
    tree = ast.parse(Path(module.__file__).read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name) and t.id.isupper()}
    return {n for n in names if not n.startswith("_")}


@pytest.mark.parametrize("name", ["vtex", *_public_modules()])
def test_all_lists_what_the_module_defines(name):
    module = importlib.import_module(name)
    assert hasattr(module, "__all__"), f"{name} has no __all__"
    missing = sorted(n for n in module.__all__ if not hasattr(module, n))
    assert not missing, f"{name}.__all__ names what it does not have: {missing}"
    if name != "vtex":
        unlisted = sorted(_defined(module) - set(module.__all__))
        assert not unlisted, f"{name} defines public names its __all__ leaves out: {unlisted}"


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
CITED = re.compile(r"\bvtex((?:\.[A-Za-z_][A-Za-z0-9_]*)+)")


def _cited():
    """(document, dotted name) of every ``vtex.x.y`` the docs write."""
    for doc in DOCS:
        for m in CITED.finditer(doc.read_text()):
            yield doc.relative_to(ROOT), "vtex" + m.group(1)


def test_every_name_the_docs_cite_is_exported_by_its_module():
    """``vtex.mapping.Wind`` in a doc means ``Wind`` is in ``vtex.mapping.__all__``; a class's
    members (``vtex.Shell.from_surface``) are found on the class; private modules are skipped."""
    wrong = set()
    for doc, dotted in _cited():
        parts = dotted.split(".")
        module, i = vtex, 1
        while i < len(parts) and f"{module.__name__}.{parts[i]}" in MODULES:
            module, i = importlib.import_module(f"{module.__name__}.{parts[i]}"), i + 1
        if i == len(parts) or any(p.startswith("_") for p in [*module.__name__.split("."), parts[i]]):
            continue  # a module cited whole, or a private one (internals named for developers)
        name = parts[i]
        if name not in getattr(module, "__all__", ()):
            wrong.add(f"{doc}: {dotted} ({name} not in {module.__name__}.__all__)")
            continue
        obj = getattr(module, name)
        for attr in parts[i + 1:]:
            if not hasattr(obj, attr):
                wrong.add(f"{doc}: {dotted} ({attr} not on {name})")
                break
            obj = getattr(obj, attr)
    assert not wrong, "\n".join(sorted(wrong))

