"""MapGR overfits four cached samples: the loss falls >= 10x and mAP_2 reaches 0.9."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from mapdata.mapgr.degrade import DegradeConfig
from mapdata.mapgr.train import train


@pytest.mark.slow
def test_overfits_four_samples(mapgr_cache: Path, tmp_path: Path, tiny_run: Any) -> None:
    """Loss falls >= 10x and mAP_2 on the training samples reaches 0.9 (clean mask input)."""
    run = tiny_run(
        mapgr_cache,
        tmp_path / "overfit",
        val_data=str(mapgr_cache),
        steps=200,
        batch_size=4,
        warmup_steps=10,
        log_every=25,
        model={"dropout": 0.0, "num_layers": 2, "global_layers": 1},
        degrade=DegradeConfig.none(),
    )
    result = train(run)
    assert result.first_loss is not None
    assert result.first_loss / result.final_loss >= 10.0
    (val,) = result.validation
    assert val["mAP_2"] >= 0.9, val
    predictions = pq.read_table(tmp_path / "overfit" / val["predictions"])
    assert predictions.num_rows == 4
