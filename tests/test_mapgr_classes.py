"""train_mapgr takes its classes from the cache: a four-class cache (centerlines) gives a
four-way class head, four GRL mask channels and validation AP for the four classes."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from mapdata.cache.writer import CacheWriter
from mapdata.mapgr.train import CHECKPOINT_NAME, train
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import ALL_CLASS_NAMES, GTConfig
from tests.conftest import MAPGR_GT_CONFIG


@pytest.mark.slow
def test_four_class_cache_trains_a_four_class_model(tmp_path: Path, tiny_run) -> None:
    config = replace(GTConfig(**MAPGR_GT_CONFIG), classes=ALL_CLASS_NAMES)
    cache = tmp_path / "cache"
    with CacheWriter(cache, config, "synthetic", "val") as writer:
        for sample in synthetic_samples(4, config, seed=1, counts=(2, 1, 2, 3), vertices=10):
            writer.add(sample)
    run = tiny_run(cache, tmp_path / "run", steps=2, val_data=str(cache))
    result = train(run)
    assert result.steps == 2
    state = torch.load(tmp_path / "run" / CHECKPOINT_NAME, weights_only=True)
    model = state["model"]
    for layer in range(run.model.num_layers):  # the last Linear of each layer's class head
        assert model[f"heads.{layer}.classify.3.weight"].shape[0] == 4
    for layer in range(run.model.global_layers):  # GRL's 1x1 conv to the mask channels
        assert model[f"grl.{layer}.cnn.4.weight"].shape[0] == 4
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["config"]["model"]["num_classes"] == 4
    assert sorted(metrics["val"][-1]["ap"]) == sorted(ALL_CLASS_NAMES)
