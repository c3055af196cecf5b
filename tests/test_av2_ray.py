"""`prepare_av2 --executor ray` on a local Ray: the same cache contents as a local run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # loopback-only local Ray
pytest.importorskip("ray", reason="ray is not installed (pip install 'mapdata[ray]')")

from mapdata.cache.reader import MapCache
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from tests.conftest import REPO_ROOT

pytestmark = [pytest.mark.ray, pytest.mark.slow]


def test_ray_and_local_runs_write_the_same_samples(tmp_path: Path) -> None:
    split = tmp_path / "av2" / "val"
    for k in range(2):
        write_av2_log(split, SyntheticAv2Log(f"log-{k}", seed=k, num_sweeps=4))
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    caches = {}
    for executor in ("local", "ray"):
        out = tmp_path / executor
        args = ["--root", str(split), "--split", "val", "--out", str(out), "--workers", "2"]
        result = subprocess.run(
            [sys.executable, "-m", "mapdata.cli.prepare_av2", *args, "--executor", executor],
            env=env,
            capture_output=True,
            text=True,
            timeout=400,
        )
        assert result.returncode == 0, result.stderr[-2000:]
        assert "wrote 8 samples" in result.stdout
        caches[executor] = MapCache(out)
    local, ray_cache = caches["local"], caches["ray"]
    assert len(local) == len(ray_cache) == 8
    for i in range(len(local)):
        a, b = local[i], ray_cache[i]
        assert a.sample_id == b.sample_id
        assert np.array_equal(a.instance_points, b.instance_points)
