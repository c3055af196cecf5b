"""train_mapgr under torchrun: two CPU processes (gloo) train one model."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from mapdata.mapgr.train import CHECKPOINT_NAME, METRICS_NAME

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_ddp_under_torchrun_on_cpu(mapgr_cache: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2"]
    command += ["--standalone", "-m", "mapdata.cli.train_mapgr"]
    command += ["--data", str(mapgr_cache), "--out", str(run_dir), "--steps", "2"]
    command += ["--batch-size", "1", "--embed-dims", "32", "--num-queries", "8", "--num-layers"]
    command += ["3", "--grl-hidden", "64", "--threads", "1", "--quiet"]
    result = subprocess.run(
        command,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_NUM_THREADS": "1"},
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads((run_dir / METRICS_NAME).read_text())
    assert metrics["world_size"] == 2
    assert torch.load(run_dir / CHECKPOINT_NAME, weights_only=True)["step"] == 2
