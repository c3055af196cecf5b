"""Shared test fixtures: where the real dataset fixtures live, and a clean skip when absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI explores a fixed sequence of examples (a red run is then reproducible and never a dice
# roll); developers' runs draw fresh examples each time and so keep finding new cases.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root: the PYTHONPATH of subprocesses, so they import this checkout."""
    return REPO_ROOT


def fixtures_root() -> Path:
    """../shared/fixtures beside the repository, or $MAPDATA_FIXTURES when set."""
    override = os.environ.get("MAPDATA_FIXTURES")
    return Path(override) if override else REPO_ROOT.parent / "shared" / "fixtures"


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    root = fixtures_root()
    if not root.is_dir():
        pytest.skip(f"real dataset fixtures not found at {root} (set MAPDATA_FIXTURES)")
    return root


@pytest.fixture(scope="session")
def av2_sensor_val(fixtures_dir: Path) -> Path:
    path = fixtures_dir / "av2" / "sensor" / "val"
    if not path.is_dir():
        pytest.skip(f"AV2 sensor fixtures not found at {path}")
    return path
