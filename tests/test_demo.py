"""`mapdata demo` end to end on its own schedule: every stage runs, leaves its outputs, and the
model has learned (mAP_2 >= 0.3 on the nuScenes mini_val cache; the demo aims at >= 0.5)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapdata.cache.reader import MapCache
from mapdata.demo import DEMO_PICTURE_INDEX, DEMO_PRESET, DEMO_TRAIN_OPTIONS, main


@pytest.mark.slow
def test_demo_runs_every_stage_and_learns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # One thread: steady on a shared machine (two threads were 50x slower under load).
    assert main(["--out", str(tmp_path), "--workers", "1", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "demo done in" in out and "where everything is" in out
    assert f"preset {DEMO_PRESET}" in out
    assert "train_mapgr from the six synthetic cameras" in out and "--input cameras" in out
    assert f"demo options {' '.join(DEMO_TRAIN_OPTIONS)}" in out
    for name, frames in (("nuscenes-mini_train", 120), ("nuscenes-mini_val", 40), ("av2-val", 60)):
        assert len(MapCache(tmp_path / "cache" / name)) == frames
    metrics = json.loads((tmp_path / "eval" / "nuscenes-mini_val.json").read_text())
    assert metrics["num_samples"] == 40
    assert metrics["mAP_2"] >= 0.3, metrics
    config = json.loads((tmp_path / "runs" / "mapgr" / "metrics.json").read_text())["config"]
    assert config["model"]["input"] == "cameras" and not any(config["degrade"].values())
    pictures = sorted(p.name for p in (tmp_path / "pictures").glob("*.png"))
    assert pictures == ["av2_val_0.png", f"nuscenes_val_{DEMO_PICTURE_INDEX}_pred.png"]
    assert all((tmp_path / "pictures" / p).stat().st_size > 10_000 for p in pictures)
