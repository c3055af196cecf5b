"""Every ```python block of README.md and docs/*.md runs as written after `mapdata demo`.

The blocks read the demo's output (`mapdata-demo/` in the folder the demo ran in), so a short
demo (a few training steps: the pipeline, not the learning) runs once for this module and each
block runs in its own interpreter with that folder as the working directory. A block that
cannot run alone (a fragment of someone else's class, a Ray cluster, a torchrun process) says
so on its first line, `# Not standalone: ...`, and is left out here; nothing else is.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mapdata.demo import main as demo_main
from tests.conftest import REPO_ROOT

NOT_STANDALONE = "# Not standalone:"
PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
DOCUMENTS = [REPO_ROOT / "README.md", *sorted((REPO_ROOT / "docs").glob("*.md"))]


def python_blocks() -> list[tuple[str, int, str]]:
    """(document, block number, code) of every python block."""
    return [
        (path.relative_to(REPO_ROOT).as_posix(), number, code)
        for path in DOCUMENTS
        for number, code in enumerate(PYTHON_BLOCK.findall(path.read_text()))
    ]


BLOCKS = python_blocks()
RUNNABLE = [block for block in BLOCKS if not block[2].startswith(NOT_STANDALONE)]


def test_the_readme_and_docs_have_runnable_blocks() -> None:
    readme = [number for name, number, _ in RUNNABLE if name == "README.md"]
    assert len(readme) >= 2, "the README's Reading-the-cache blocks must stay runnable"
    assert len(RUNNABLE) >= 7, [(name, number) for name, number, _ in RUNNABLE]


@pytest.fixture(scope="module")
def demo_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding `mapdata-demo/`, the output of a short demo (every stage, 2 steps)."""
    folder = tmp_path_factory.mktemp("snippets")
    argv = ["--out", str(folder / "mapdata-demo"), "--steps", "2", "--workers", "1"]
    assert demo_main([*argv, "--threads", "1"]) == 0
    return folder


@pytest.mark.slow
@pytest.mark.parametrize(
    ("document", "number", "code"), RUNNABLE, ids=[f"{d}#{n}" for d, n, _ in RUNNABLE]
)
def test_python_block_runs_after_the_demo(
    demo_folder: Path, document: str, number: int, code: str
) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=demo_folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, f"{document} python block {number} failed:\n{done.stderr}"
