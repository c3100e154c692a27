"""Every code block of the docs runs as written: README.md and every page under docs/ (found by
a glob, so a new page is tested without being listed).

- Each page runs in a fresh temporary folder of its own (what its examples write stays out of
  the repository; data comes from :mod:`vtex.examples`, never from repository files), its
  blocks in order, its ```python blocks in one namespace.
- ```bash, ```sh and ```console blocks run line by line (``&&`` chains command by command,
  ``#`` comments stripped; in ```console blocks only the lines after a ``$`` prompt, the
  others being output): ``vtex ...`` with this environment's ``vtex``
  script, ``python ...`` with this interpreter, each in the page's folder and expected to exit
  with 0. Skipped, because they set up or test the repository rather than use vtex:
  ``pip install``, ``git clone`` and ``cd`` of the repository, and the developer loop of the
  README run from a checkout (``python -m venv``, activating it, ``pytest``, ``python tools/...``,
  ``ruff``, ``clang-format``, ``.ci/run``, and ``tools/docs.sh``, the site's build, which
  tests/test_gallery.py runs). Any other command fails the test, so that a block
  cannot hold a command that is never run.
- ```toml blocks whose first line is a comment naming a file (``# bowl.toml: ...``) are written
  to that file in the page's folder, for the commands after them; those that are scene files
  (with a ``[camera]`` table) must load (:func:`vtex.scenefile.load_scene`); other TOML is
  shown.
- ```text blocks (output, formulas, error messages) are not run, nor MyST directives
  (```{toctree}: the Sphinx site's structure). A block must name its language: a bare fence
  fails.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BUILT = ("docs/_build/", "docs/auto_examples/")  # the Sphinx site's output, made by tools/docs.sh
PAGES = sorted(q for q in (str(p.relative_to(ROOT)) for p in [ROOT / "README.md", *(ROOT / "docs").glob("**/*.md")])
               if not q.startswith(BUILT))
FENCE = re.compile(r"^```(\S*)[^\n]*\n(.*?)^```[ \t]*$", re.S | re.M)
SHELL = {"bash", "sh", "console", "shell"}
LANGUAGES = {"python", "toml", "text", *SHELL}
SLOW_PAGES = {"README.md", "docs/debugging.md", "docs/distributed.md"}  # CLI renders, screenshots, clusters
VTEX = Path(sys.executable).with_name("vtex")


def _skipped(words: list[str]) -> bool:
    """The set-up and developer-loop commands the docstring lists (after any ``NAME=value``)."""
    while len(words) > 1 and re.match(r"[A-Z_][A-Z0-9_]*=", words[0]):
        words = words[1:]
    head = words[0]
    if head in ("pip", "pip3") or words[:3] == [head, "-m", "pip"] and head.startswith("python"):
        return True
    if head in ("cd", ".", "source", "pytest", "ruff", "clang-format", ".ci/run", "tools/docs.sh") \
            or words[:2] == ["git", "clone"]:
        return True
    return head.startswith("python") and len(words) > 1 and (words[1:3] == ["-m", "venv"]
                                                             or words[1].startswith("tools/"))


def _commands(code: str, console: bool = False):
    """The commands of a shell block: continuation lines joined, comments dropped; of a console
    block, the lines after a ``$`` prompt."""
    for line in code.replace("\\\n", " ").splitlines():
        line = line.strip()
        if console:
            if not line.startswith("$ "):
                continue  # output
            line = line[2:]
        for part in line.split("&&"):
            words = shlex.split(part, comments=True)
            if words:
                yield words


def _run_shell(code: str, where: str, folder: Path, console: bool = False) -> None:
    env = {**os.environ, "PATH": f"{VTEX.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    for words in _commands(code, console):
        if _skipped(words):
            continue
        if words[0] == "vtex":
            argv = [str(VTEX), *words[1:]]
        elif words[0] in ("python", "python3"):
            argv = [sys.executable, *words[1:]]
        else:
            raise AssertionError(f"{where}: {shlex.join(words)!r} is neither vtex nor python nor a skipped set-up "
                                 "command (see tests/test_docs.py); fence shown-only text as ```text")
        run = subprocess.run(argv, cwd=folder, env=env, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, f"{where}: {shlex.join(words)} exited {run.returncode}:\n{run.stderr[-3000:]}"


def _check_toml(code: str, where: str, folder: Path) -> None:
    named = re.match(r"#\s*([\w.-]+\.toml)\b", code)
    if named:
        (folder / named[1]).write_text(code)
    if not re.search(r"^\[camera\]", code, re.M):
        return
    from vtex.scenefile import load_scene

    path = folder / (named[1] if named else "docs_scene.toml")
    path.write_text(code)
    try:
        load_scene(path)
    except Exception as exc:
        raise AssertionError(f"{where}: the scene file does not load:\n{code}") from exc


def test_the_glob_finds_the_pages():
    assert {"README.md", "docs/authoring.md", "docs/mapping.md", "docs/core.md", "docs/interop.md",
            "docs/debugging.md", "docs/design/0001-curved-ray-core.md"} <= set(PAGES)
    assert all((ROOT / p).is_file() for p in PAGES)


def _slug(heading: str) -> str:
    """A heading's anchor as GitHub and MyST make it: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_relative_links_resolve():
    """Every relative link of a page names a file that exists, and its #fragment one of the
    target page's headings (the pages stand alone: nothing outside the repository)."""
    text = {p: FENCE.sub("", (ROOT / p).read_text()) for p in PAGES}
    anchors = {p: {_slug(h) for h in re.findall(r"^#+ (.*)$", t, re.M)} for p, t in text.items()}
    broken = []
    for page, t in text.items():
        for link in re.findall(r"\]\(([^)\s]+)\)", t):
            if re.match(r"[a-z]+:", link):
                continue  # http(s), mailto
            file, _, fragment = link.partition("#")
            target = (ROOT / page).parent / file if file else ROOT / page
            if os.path.relpath(target.resolve(), ROOT).startswith(BUILT):
                continue  # a page the Sphinx build makes (the gallery's)
            if not target.resolve().is_relative_to(ROOT) or not target.exists():
                broken.append(f"{page}: {link} (no such file in the repository)")
            elif fragment and target.suffix == ".md":
                if fragment not in anchors.get(str(target.resolve().relative_to(ROOT)), set()):
                    broken.append(f"{page}: {link} (no such heading)")
    assert not broken, "\n".join(broken)


def test_the_command_split():
    """What the shell runner runs and skips, on the README's forms."""
    got = list(_commands("pip install . && vtex demo --size 96x48   # a comment\nvtex info a.vtex\n"
                         "vtex render x \\\n  -o y.png\n"))
    assert got == [["pip", "install", "."], ["vtex", "demo", "--size", "96x48"], ["vtex", "info", "a.vtex"],
                   ["vtex", "render", "x", "-o", "y.png"]]
    assert list(_commands("$ vtex info a.vtex\na.vtex\n  resolution  16^3\n", console=True)) == [
        ["vtex", "info", "a.vtex"]]
    assert [_skipped(w) for w in got] == [True, False, False, False]
    setup = ("python -m venv .venv", ". .venv/bin/activate", "pytest -m 'not slow'", "python tools/bench.py",
             "git clone URL", "cd vtex", "ruff check .", "python -m pip install -e .", "tools/docs.sh",
             "VTEX_DOCS_GALLERY=0 tools/docs.sh")
    assert all(_skipped(shlex.split(c)) for c in setup)
    assert not any(_skipped(shlex.split(c)) for c in ("python -c 'print(1)'", "git status", "rm -rf x"))


@pytest.mark.parametrize("page", [pytest.param(p, marks=[pytest.mark.slow] if p in SLOW_PAGES else [], id=p)
                                  for p in PAGES])
def test_code_blocks_run(page, tmp_path, monkeypatch):
    blocks = FENCE.findall((ROOT / page).read_text())
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", os.environ.get("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow"))
    namespace: dict = {"__name__": "__docs__"}
    for k, (language, code) in enumerate(blocks):
        start = time.perf_counter()
        where = f"{page}, block {k + 1} (```{language})"
        if language.startswith("{"):
            continue  # a MyST directive
        assert language in LANGUAGES, f"{where}: a block must name its language, one of {sorted(LANGUAGES)}"
        if language == "python":
            try:
                exec(compile(code, where, "exec"), namespace)
            except Exception as exc:  # the block and its error, together
                raise AssertionError(f"{where} fails:\n{code}") from exc
        elif language in SHELL:
            _run_shell(code, where, tmp_path, console=language == "console")
        elif language == "toml":
            _check_toml(code, where, tmp_path)
        print(f"{where}: {time.perf_counter() - start:.1f} s")  # pytest -s shows where the time goes
    assert Path.cwd() == tmp_path
