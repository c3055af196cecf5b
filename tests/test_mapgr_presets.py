"""train_mapgr presets and --help, and the AMP / CUDA code paths as far as a CPU reaches them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from mapdata.cli import train_mapgr
from mapdata.mapgr.config import LossConfig, ModelConfig
from mapdata.mapgr.distributed import Distributed, autocast, run_device
from mapdata.mapgr.losses import mapgr_loss
from mapdata.mapgr.model import build_model
from mapdata.mapgr.predict import decode_predictions
from mapdata.mapgr.presets import PRESETS
from mapdata.mapgr.train import TrainConfig
from mapdata.synthetic.batches import synthetic_batch

REPO_ROOT = Path(__file__).resolve().parent.parent
BASE = ["--data", "d", "--out", "o"]


def test_help_shows_a_text_and_a_default_for_every_option() -> None:
    parser = train_mapgr._parser()
    options = [a for a in parser._actions if a.option_strings and a.dest != "help"]
    assert len(options) >= 25
    for action in options:
        assert action.help, action.option_strings
        assert "(default:" in action.help or "(required)" in action.help, action.help
    text = parser.format_help()
    assert "paper 256, cpu-small 64" in " ".join(text.split())


def test_paper_preset_is_the_library_defaults() -> None:
    config = train_mapgr.config_from_args(train_mapgr._parser().parse_args(BASE))
    defaults = TrainConfig(data="d", out="o")
    assert config.model == ModelConfig()
    for name in ("steps", "batch_size", "lr", "warmup_steps", "grad_clip", "weight_decay"):
        assert getattr(config, name) == getattr(defaults, name), name


def test_cpu_small_preset_and_explicit_options_win() -> None:
    parse = train_mapgr._parser().parse_args
    small = train_mapgr.config_from_args(parse([*BASE, "--preset", "cpu-small"]))
    preset = PRESETS["cpu-small"]
    assert small.model == preset.model and small.lr == preset.lr and small.steps == preset.steps
    assert small.model.dropout == 0.0
    mixed = train_mapgr.config_from_args(
        parse([*BASE, "--preset", "cpu-small", "--embed-dims", "32", "--steps", "7", "--no-grg"])
    )
    assert mixed.model.embed_dims == 32 and mixed.steps == 7
    assert mixed.model.num_queries == preset.model.num_queries
    assert mixed.model.grl and not mixed.model.grg


def test_bfloat16_autocast_forward_loss_and_decoding() -> None:
    """The --amp path's dtypes (bfloat16 activations into float32 losses and matching)."""
    torch.manual_seed(0)
    config = ModelConfig(
        num_points=6,
        embed_dims=32,
        num_queries=8,
        num_layers=3,
        num_heads=4,
        ffn_dims=64,
        encoder_channels=16,
        grl_hidden=64,
        grl_map_size=(10, 5),
        grl_cnn_channels=8,
        grg_pool_size=(5, 3),
        grg_embed_dims=16,
    )
    model = build_model(config, (40, 20), 3)
    batch = synthetic_batch(batch_size=2)
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        output = model(batch)
    assert output.class_logits[-1].dtype == torch.bfloat16  # the path was exercised
    loss, parts = mapgr_loss(output, batch, LossConfig(), (60.0, 30.0))
    assert loss.dtype == torch.float32
    assert all(torch.isfinite(torch.tensor(value)) for value in parts.values())
    loss.backward()
    assert all(p.grad is None or bool(torch.isfinite(p.grad).all()) for p in model.parameters())
    (first, _) = decode_predictions(output, ["a", "b"], (-30.0, -15.0, 30.0, 15.0))
    assert first.polylines.dtype.name == "float32" and first.polylines.shape == (8 * 3, 6, 2)


def test_cuda_paths_without_a_gpu(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="no CUDA device"):
        run_device("cuda", Distributed(0, 1, 0))
    assert run_device("cpu", Distributed(0, 1, 0)) == torch.device("cpu")
    assert autocast(True, torch.device("cpu"))._enabled is False  # --amp is CUDA only
    assert train_mapgr.main([*BASE, "--device", "cuda", "--steps", "1"]) == 2


def _gpu_check_dry_run(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", str(REPO_ROOT / "scripts" / "gpu_check.sh"), "--device", "cpu", "--tiny"]
        + ["--train-frames", "8", "--val-frames", "4", "--quiet", *extra],
        capture_output=True,
        text=True,
        env={
            **os.environ,
            "PYTHONPATH": str(REPO_ROOT),
            "OUT": str(tmp_path),
            "PY": sys.executable,
        },
        timeout=600,
    )


@pytest.mark.slow
def test_gpu_check_script_dry_run_on_cpu(tmp_path: Path) -> None:
    result = _gpu_check_dry_run(tmp_path, "--input", "mask", "--steps", "40")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert report["failures"] == [] and report["steps"] == 40
    assert report["loss_last_tenth"] < 0.7 * report["loss_first_tenth"]
    assert report["ms_per_step"] > 0 and report["samples_per_second"] > 0
    assert "all checks passed" in result.stdout


@pytest.mark.slow
def test_gpu_check_camera_model_dry_run_on_cpu(tmp_path: Path) -> None:
    """The camera model's GPU check on a tiny model and 80 x 45 rendered images."""
    result = _gpu_check_dry_run(tmp_path, "--input", "cameras", "--steps", "20")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert report["failures"] == [] and report["input"] == "cameras" and report["steps"] == 20
    assert report["loss_last_tenth"] < 0.7 * report["loss_first_tenth"]
