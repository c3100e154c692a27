"""Every public callable of vtex carries a numpydoc docstring with Parameters and Returns sections.

The public names are found by import, not listed here: ``vtex.__all__``, the ``__all__`` of every
public module (a module path without a part that starts with an underscore: vtex.deform, vtex.viz,
vtex.viz.rays, ...), and the public methods and properties of the public classes (names without a
leading underscore, plus ``__call__`` where a vtex class defines it; inherited ones count when a
vtex class defines them, not those of ``object``, ``tuple`` or ``Exception``). A class is
documented as numpydoc does it: its constructor's parameters are listed in the class docstring.

Each docstring is parsed with :mod:`numpydoc.docscrape` and must have

- a one-line summary;
- a Parameters section naming exactly the callable's parameters, in order (from
  :func:`inspect.signature`, without self/cls; ``*args`` and ``**kwargs`` written so), when it
  has any, and none it does not have;
- a Returns (or Yields) section when it returns something: the return annotation decides where
  there is one (``-> None`` needs none); otherwise the source does, as numpydoc's RT01 reads it
  (a ``return`` with a value outside nested functions, or a ``yield``). Properties need only the
  summary.

and must pass these checks of :func:`numpydoc.validate.validate` (:data:`VALIDATE`): unknown or
misordered sections (GL06, GL07), reST directives missing their ``::`` (GL10), a parameter
without a type (PR04) or description (PR07), ``name: type`` written without the space numpydoc
needs to split it (PR10), a return value without a description (RT03), and a generator without
Yields (YD01). The style codes (capitals, full stops, See Also, Examples on every callable) are
left out: the examples are required per module by test_doctests.py.

A failing test reports every callable at once with what it lacks.
"""

from __future__ import annotations

import ast
import functools
import importlib
import importlib.util
import inspect
import pkgutil
import textwrap
import warnings

import pytest

import vtex

numpydoc = pytest.importorskip("numpydoc", reason="numpydoc parses the docstrings (vtex[test])")
from numpydoc.docscrape import NumpyDocString  # noqa: E402
from numpydoc.validate import validate  # noqa: E402

VALIDATE = ("GL06", "GL07", "GL10", "PR04", "PR07", "PR10", "RT03", "YD01")


def _public(name: str) -> bool:
    return not any(part.startswith("_") for part in name.split("."))


def _modules() -> list:
    """vtex and its public modules, found by walking the package (vtex.viz needs pyvista)."""
    names = ["vtex"] + sorted(m.name for m in pkgutil.walk_packages(vtex.__path__, "vtex.") if _public(m.name))
    if importlib.util.find_spec("pyvista") is None:
        names = [n for n in names if n != "vtex.viz" and not n.startswith("vtex.viz.")]
    return [importlib.import_module(n) for n in names]


def _ours(obj) -> bool:
    return (getattr(obj, "__module__", None) or "").split(".")[0] == "vtex"


class Item:
    """One public callable: its dotted name, what kind it is and the object that holds its docstring."""

    def __init__(self, name: str, kind: str, obj, call=None):
        self.name, self.kind, self.obj = name, kind, obj
        # what inspect.signature reads: the function itself; a class's constructor (None: inherited
        # from object, tuple or Exception, whose arguments are not vtex's to document)
        self.call = call if kind == "class" else obj


def _members(cls_name: str, cls) -> list[Item]:
    """The public methods and properties a vtex class defines or inherits from a vtex class."""
    items, seen = [], set()
    for klass in cls.__mro__:
        if not _ours(klass):
            continue
        for name, raw in vars(klass).items():
            if name in seen or (name.startswith("_") and name != "__call__"):
                continue
            seen.add(name)
            full = f"{cls_name}.{name}"
            if isinstance(raw, (property, functools.cached_property)):
                items.append(Item(full, "property", raw))
            elif isinstance(raw, staticmethod):
                items.append(Item(full, "function", raw.__func__))
            elif isinstance(raw, classmethod):
                items.append(Item(full, "method", raw.__func__))
            elif inspect.isfunction(raw):
                items.append(Item(full, "method", raw))
    return items


@functools.cache
def public_callables() -> tuple[Item, ...]:
    """Every public function, class, method and property, each once (under its first public name)."""
    items, seen = [], set()
    for module in _modules():
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            if inspect.ismodule(obj) or id(obj) in seen:
                continue
            if inspect.isclass(obj) and _ours(obj):
                seen.add(id(obj))
                full = f"{module.__name__}.{name}"
                ctor = any("__init__" in vars(k) or "__new__" in vars(k) for k in obj.__mro__ if _ours(k))
                items.append(Item(full, "class", obj, call=obj if ctor else None))
                items += _members(full, obj)
            elif inspect.isfunction(obj) and _ours(obj):
                seen.add(id(obj))
                items.append(Item(f"{module.__name__}.{name}", "function", obj))
    return tuple(items)


def _parameters(item: Item) -> list[str]:
    """The parameters a docstring must list: the signature's, without self/cls, stars written."""
    if item.call is None:
        return []
    try:
        sig = inspect.signature(item.call)
    except (TypeError, ValueError):
        return []
    names = []
    for p in sig.parameters.values():
        names.append({p.VAR_POSITIONAL: f"*{p.name}", p.VAR_KEYWORD: f"**{p.name}"}.get(p.kind, p.name))
    if item.kind == "method" and names:
        names = names[1:]  # self or cls
    return names


def _returns_something(func) -> bool:
    """Whether a function returns a value: its annotation says, else its source (numpydoc's reading)."""
    func = inspect.unwrap(func)
    ann = func.__annotations__.get("return", inspect.Parameter.empty)
    if ann is not inspect.Parameter.empty:
        return ann not in (None, "None", type(None))
    if inspect.isgeneratorfunction(func):
        return True
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    except (OSError, TypeError, SyntaxError):
        return False

    def returns(node, top=False):
        if not top and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            return False
        if isinstance(node, ast.Return) and node.value is not None:
            if not (isinstance(node.value, ast.Constant) and node.value.value is None):
                return True
        return any(returns(child) for child in ast.iter_child_nodes(node))

    return returns(tree.body[0], top=True)


def _doc_names(doc: NumpyDocString, section: str) -> list[str]:
    return [n.strip().replace("\\", "") for entry in doc[section] for n in entry.name.split(",") if n.strip()]


def problems(item: Item, numpydoc_checks: bool = True) -> list[str]:
    """What the docstring of one public callable lacks (an empty list when it is complete)."""
    raw = item.obj.__doc__ if item.kind != "property" else (item.obj.__doc__ or "")
    if not raw or not raw.strip():
        return ["no docstring"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # docscrape warns of an unknown section or a malformed one
        try:
            doc = NumpyDocString(inspect.cleandoc(raw))
        except Exception as e:  # noqa: BLE001 (a parse error is the finding)
            return [f"docstring does not parse: {e}"]
    out = []
    if not doc["Summary"] or not "".join(doc["Summary"]).strip():
        out.append("no summary")
    elif len(doc["Summary"]) > 1:
        out.append(f"summary over {len(doc['Summary'])} lines (one line, then a blank line)")
    if item.kind == "property":
        return out
    want = _parameters(item)
    have = _doc_names(doc, "Parameters") + _doc_names(doc, "Other Parameters")
    if want != have:
        missing = [p for p in want if p not in have]
        extra = [p for p in have if p not in want]
        if not have:
            out.append(f"no Parameters section (parameters: {', '.join(want)})")
        elif missing or extra:
            found = [f"missing {', '.join(missing)}"] if missing else []
            found += [f"not in the signature {', '.join(extra)}"] if extra else []
            out.append("Parameters " + "; ".join(found))
        else:
            out.append(f"Parameters out of order: signature ({', '.join(want)}), documented ({', '.join(have)})")
    if item.kind != "class" and _returns_something(item.obj) and not (doc["Returns"] or doc["Yields"]):
        out.append("no Returns section")
    if not numpydoc_checks:
        return out
    try:
        result = validate(item.name)
    except Exception as e:  # noqa: BLE001
        return out + [f"numpydoc.validate failed: {e}"]
    out += [f"{code} {message}" for code, message in result["errors"] if code in VALIDATE]
    return out


def test_the_walk_finds_the_api():
    items = public_callables()
    names = {i.name for i in items}
    assert len(items) > 100, f"the walk found only {len(items)} public callables"
    assert {"vtex.Texel", "vtex.Texel.from_implicit", "vtex.render", "vtex.deform.Twist",
            "vtex.implicit.sphere", "vtex.mapping.build", "vtex.Image.save"} <= names
    kinds = {i.kind for i in items}
    assert {"class", "function", "method", "property"} <= kinds


def test_every_public_callable_is_documented():
    failures = []
    for item in public_callables():
        found = problems(item)
        if found:
            failures.append(f"{item.name} ({item.kind}): " + "; ".join(found))
    assert not failures, (f"{len(failures)} of {len(public_callables())} public callables lack numpydoc sections:\n"
                          + "\n".join(failures))


def test_the_check_catches_a_bare_docstring():
    def f(a, b=1, *rest, **options) -> int:
        """Add things up."""
        return a

    def g(a, b=1, *rest, **options) -> int:
        """Add things up.

        Parameters
        ----------
        a : int
            The first.
        b : int, default 1
            The second.
        *rest : int
            More.
        **options : dict
            Settings.

        Returns
        -------
        int
            The sum.
        """
        return a

    assert problems(Item("f", "function", f), numpydoc_checks=False) == [
        "no Parameters section (parameters: a, b, *rest, **options)", "no Returns section"]
    assert problems(Item("g", "function", g), numpydoc_checks=False) == []
