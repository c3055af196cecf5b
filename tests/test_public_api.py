"""The public API in mapdata/__init__.py: every name resolves, heavy parts load lazily."""

from __future__ import annotations

import subprocess
import sys

import pytest

import mapdata
from tests.conftest import REPO_ROOT


def test_every_exported_name_resolves() -> None:
    for name in mapdata.__all__:
        assert getattr(mapdata, name) is not None, name
    with pytest.raises(AttributeError, match="no_such_thing"):
        _ = mapdata.no_such_thing


def test_import_does_not_load_the_cache_torch_or_numba() -> None:
    probe = (
        "import sys, mapdata; "
        "print(*(name in sys.modules for name in ('pyarrow', 'torch', 'numba')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=REPO_ROOT, check=True
    )
    assert out.stdout.split() == ["False", "False", "False"]
