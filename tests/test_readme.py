"""The README's Python examples run as written (in order, as one session would)."""

from __future__ import annotations

import re

from conftest import REPO_ROOT


def test_readme_python_examples_run(capsys):
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 3
    namespace: dict[str, object] = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102
    out = capsys.readouterr().out
    assert "(960, 31, 3)" in out  # the shape the README comment promises
