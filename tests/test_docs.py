"""The docs' Python code blocks run as written (from the repository's root, in one namespace
per page, in order), on the pages listed here."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = ["docs/interop.md"]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


@pytest.mark.parametrize("page", PAGES)
def test_code_blocks_run(page, monkeypatch):
    blocks = BLOCK.findall((ROOT / page).read_text())
    assert blocks, f"{page} has no python code block"
    monkeypatch.chdir(ROOT)
    namespace: dict = {"__name__": "__docs__"}
    for k, code in enumerate(blocks):
        try:
            exec(compile(code, f"{page}, block {k + 1}", "exec"), namespace)
        except Exception as exc:  # the block and its error, together
            raise AssertionError(f"{page}, block {k + 1} fails:\n{code}") from exc
    assert os.getcwd() == str(ROOT)
