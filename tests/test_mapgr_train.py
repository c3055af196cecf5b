"""MapGR training from a small cache of road scenes: exact resume, seeding, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
import torch

from mapdata.cli import train_mapgr
from mapdata.errors import InputError
from mapdata.mapgr.data import CacheData
from mapdata.mapgr.train import CHECKPOINT_NAME, METRICS_NAME, train

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def cache_dir(mapgr_cache: Path) -> Path:
    return mapgr_cache


def load_checkpoint(run_dir: Path) -> dict:
    return torch.load(run_dir / CHECKPOINT_NAME, weights_only=True)


def assert_same_state(left: dict, right: dict) -> None:
    assert left.keys() == right.keys()
    for key in left:
        if isinstance(left[key], torch.Tensor):
            assert torch.equal(left[key], right[key]), key
        elif isinstance(left[key], dict):
            assert_same_state(left[key], right[key])
        else:
            assert left[key] == right[key], key


@pytest.mark.slow
def test_resume_continues_bit_exactly(cache_dir: Path, tmp_path: Path, tiny_run: Any) -> None:
    """Dropout and mask degradation on: the RNG state and the sampler position must resume."""
    straight = train(tiny_run(cache_dir, tmp_path / "straight", steps=4))
    interrupted = tiny_run(cache_dir, tmp_path / "resumed", steps=4, stop_at=2)
    first_half = train(interrupted)
    assert first_half.steps == 2
    assert load_checkpoint(tmp_path / "resumed")["step"] == 2
    resumed = train(replace(interrupted, stop_at=0), resume=True)
    assert resumed.final_loss == straight.final_loss
    a, b = load_checkpoint(tmp_path / "straight"), load_checkpoint(tmp_path / "resumed")
    assert a["step"] == b["step"] == 4
    assert_same_state(a["model"], b["model"])
    assert_same_state(a["optimizer"]["state"], b["optimizer"]["state"])
    assert torch.equal(a["torch_rng"], b["torch_rng"])
    logs = [
        json.loads((tmp_path / name / METRICS_NAME).read_text()) for name in ("straight", "resumed")
    ]
    losses = [[entry["loss"] for entry in log["train"]] for log in logs]
    assert losses[0] == losses[1]
    assert len(losses[0]) == 4


def test_resume_refuses_other_settings(cache_dir: Path, tmp_path: Path, tiny_run: Any) -> None:
    run = tiny_run(cache_dir, tmp_path / "run", steps=4, stop_at=2)
    train(run)
    with pytest.raises(InputError, match="lr"):
        train(replace(run, lr=1e-4, stop_at=0), resume=True)
    with pytest.raises(InputError, match="no checkpoint"):
        train(replace(run, out=str(tmp_path / "empty")), resume=True)


def test_same_seed_same_weights_other_seed_differs(
    cache_dir: Path, tmp_path: Path, tiny_run
) -> None:
    runs = {
        name: tiny_run(cache_dir, tmp_path / name, steps=2, seed=seed)
        for name, seed in (("a", 0), ("b", 0), ("c", 1))
    }
    for run in runs.values():
        train(run)
    a, b, c = (load_checkpoint(tmp_path / name)["model"] for name in "abc")
    assert_same_state(a, b)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mapdata.cli.train_mapgr", *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
        timeout=300,
    )


def test_cli_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "missing"
    assert train_mapgr.main(["--data", str(missing), "--out", str(tmp_path / "run")]) == 2
    assert f"{missing}: not a mapdata cache (no manifest.json)" in capsys.readouterr().err
    assert train_mapgr.main(["--data", str(tmp_path), "--out", "x", "--steps", "0"]) == 2
    assert "--steps" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        train_mapgr.main(["--data", str(tmp_path)])  # no --out
    assert exit_info.value.code == 2


@pytest.mark.slow
def test_cli_trains_validates_and_writes_metrics(
    cache_dir: Path, tmp_path: Path, tiny_run: Any
) -> None:
    run_dir = tmp_path / "run"
    args = ["--data", str(cache_dir), "--val-data", str(cache_dir), "--out", str(run_dir)]
    args += ["--steps", "2", "--batch-size", "2", "--embed-dims", "32", "--num-queries", "8"]
    args += ["--num-layers", "3", "--grl-hidden", "64", "--threads", "1", "--quiet"]
    result = _cli(*args)
    assert result.returncode == 0, result.stderr
    assert "train_mapgr: 2 steps" in result.stdout and "mAP_2" in result.stdout
    metrics = json.loads((run_dir / METRICS_NAME).read_text())
    (val,) = metrics["val"]
    assert 0.0 <= val["mAP_2"] <= 1.0 and set(val["ap"]) == {"divider", "ped_crossing", "boundary"}
    table = pq.read_table(run_dir / val["predictions"])
    assert table.column_names == ["sample_id", "pred_class", "pred_score", "pred_polyline"]
    data = CacheData(cache_dir)
    expected = sorted(data.sample(i).sample_id for i in range(len(data)))
    assert sorted(table.column("sample_id").to_pylist()) == expected
    assert metrics["config"]["model"]["grl"] is True


@pytest.mark.slow
def test_cli_exits_1_when_training_diverges(
    cache_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--data", str(cache_dir), "--out", str(tmp_path / "run"), "--steps", "2"]
    args += ["--lr", "1e30", "--warmup-steps", "0", "--batch-size", "1", "--embed-dims", "16"]
    args += ["--num-queries", "4", "--num-layers", "2", "--global-layers", "1"]
    args += ["--grl-hidden", "16", "--quiet"]
    assert train_mapgr.main(args) == 1
    assert "training failed: step" in capsys.readouterr().err
