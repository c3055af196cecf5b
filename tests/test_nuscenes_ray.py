"""prepare_nuscenes --executor ray on a local Ray: the same samples as the local executor."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cli.prepare_nuscenes import main
from mapdata.synthetic.nuscenes import write_nuscenes
from tests.conftest import REPO_ROOT


def _args(root: Path, out: Path) -> list[str]:
    version = ["--version", "v1.0-mini", "--split", "mini_train", "--workers", "1"]
    return ["--root", str(root), "--out", str(out), *version]


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("nus")
    write_nuscenes(root, num_scenes=4, samples_per_scene=5, seed=9, mask_resolution=None)
    return root


@pytest.mark.ray
@pytest.mark.slow
def test_ray_executor_writes_the_same_samples(dataroot: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="ray is not installed (pip install 'mapdata[ray]')")
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert main(_args(dataroot, local)) == 0
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO_ROOT),
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",  # keep a local Ray on 127.0.0.1
    }
    done = subprocess.run(
        [sys.executable, "-m", "mapdata.cli.prepare_nuscenes", *_args(dataroot, on_ray)]
        + ["--executor", "ray"],
        env=env,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "wrote 10 samples" in done.stdout
    ours, theirs = MapCache(local), MapCache(on_ray)
    assert ours.sample_ids == theirs.sample_ids
    for a, b in zip(ours, theirs, strict=True):
        assert np.array_equal(a.instance_points, b.instance_points)
        assert np.array_equal(a.instance_track_id, b.instance_track_id)
