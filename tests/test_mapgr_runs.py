"""train_mapgr's run handling: argument checks, the run directory, checkpoints around
validation, resume refusals, a merged-mask cache (reliability issue, items 3-5)."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import torch

from mapdata.cli import train_mapgr
from mapdata.mapgr import checkpoint as checkpoint_module
from mapdata.mapgr import train as train_module
from mapdata.mapgr.checkpoint import CHECKPOINT_NAME, METRICS_NAME
from mapdata.mapgr.data import CacheData
from mapdata.synthetic.road_scenes import write_road_cache
from mapdata.types import GTConfig

TINY = ["--embed-dims", "32", "--num-queries", "8", "--num-layers", "3", "--grl-hidden", "64"]
TINY += ["--steps", "2", "--batch-size", "2", "--threads", "1", "--quiet"]


def _args(cache: Path, out: Path, *extra: str) -> list[str]:
    return ["--data", str(cache), "--out", str(out), *TINY, *extra]


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--grad-clip", "-1", "--grad-clip must be >= 0"),
        ("--log-every", "0", "--log-every must be >= 1"),
        ("--num-queries", "0", "num_queries must be >= 1"),
        ("--batch-size", "0", "--batch-size must be >= 1"),
        ("--val-interval", "0", "--val-interval must be >= 1"),
    ],
)
def test_bad_numbers_exit_2_before_reading_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str, message: str
) -> None:
    out = tmp_path / "run"
    assert train_mapgr.main(_args(tmp_path / "no-cache", out, option, value)) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_out_that_is_a_file_exits_2(
    mapgr_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "a-file"
    out.write_text("not a run")
    assert train_mapgr.main(_args(mapgr_cache, out)) == 2
    assert f"{out}: --out is a file, not a run directory" in capsys.readouterr().err


def test_unwritable_out_exits_2_before_step_1(
    mapgr_cache: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Tests run as root here, where file modes do not stop writes: refuse the write check.
    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(checkpoint_module.tempfile, "NamedTemporaryFile", refuse)
    out = tmp_path / "run"
    assert train_mapgr.main(_args(mapgr_cache, out)) == 2
    assert f"{out}: --out is not writable (Permission denied)" in capsys.readouterr().err
    assert not (out / CHECKPOINT_NAME).exists()


def test_val_data_without_masks_is_refused_before_step_1(
    mapgr_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = CacheData(mapgr_cache).config
    other = write_road_cache(tmp_path / "other", 2, seed=3, config=GTConfig(resolution=0.5))
    out = tmp_path / "run"
    assert train_mapgr.main(_args(mapgr_cache, out, "--val-data", str(other))) == 2
    assert "validation cache has another GT config" in capsys.readouterr().err
    assert config.config_hash != CacheData(other).config.config_hash
    assert not (out / CHECKPOINT_NAME).exists()


@pytest.mark.slow
def test_existing_run_is_refused_unless_resume_or_overwrite(
    mapgr_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    first = _args(mapgr_cache, out, "--val-data", str(mapgr_cache))
    assert train_mapgr.main(first) == 0
    stale = out / "predictions" / "step_0000099.parquet"
    stale.write_bytes(b"an old run's predictions")
    capsys.readouterr()
    assert train_mapgr.main(first) == 2
    assert "holds a run already" in capsys.readouterr().err
    assert train_mapgr.main([*first, "--overwrite"]) == 0
    assert not stale.exists()
    assert sorted(p.name for p in (out / "predictions").iterdir()) == ["step_0000002.parquet"]


@pytest.mark.slow
def test_resume_with_another_cache_is_refused(
    mapgr_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert train_mapgr.main(_args(mapgr_cache, out, "--steps", "4")) == 0
    config = CacheData(mapgr_cache).config
    other = write_road_cache(tmp_path / "other", 4, seed=7, config=config)
    capsys.readouterr()
    assert train_mapgr.main([*_args(other, out, "--steps", "4"), "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"{out / CHECKPOINT_NAME} [data]: the checkpoint was trained on another cache" in err


@pytest.mark.slow
def test_truncated_checkpoint_exits_2_naming_it(
    mapgr_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert train_mapgr.main(_args(mapgr_cache, out, "--steps", "4")) == 0
    path = out / CHECKPOINT_NAME
    path.write_bytes(path.read_bytes()[:1000])
    capsys.readouterr()
    assert train_mapgr.main([*_args(mapgr_cache, out, "--steps", "4"), "--resume"]) == 2
    assert f"{path}: unreadable checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_failing_validation_keeps_the_checkpoint_and_resume_validates(
    mapgr_cache: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def broken(*args: object, **kwargs: object) -> dict:
        raise OSError(28, "No space left on device")

    evaluate = train_module.evaluate_predictions
    monkeypatch.setattr(train_module, "evaluate_predictions", broken)
    out = tmp_path / "run"
    args = _args(mapgr_cache, out, "--val-data", str(mapgr_cache))
    assert train_mapgr.main(args) == 1
    err = capsys.readouterr().err
    assert f"checkpoint {out / CHECKPOINT_NAME} of step 2 is kept" in err
    assert "No space left on device" in err
    assert torch.load(out / CHECKPOINT_NAME, weights_only=True)["step"] == 2
    monkeypatch.setattr(train_module, "evaluate_predictions", evaluate)
    assert train_mapgr.main([*args, "--resume"]) == 0
    (val,) = json.loads((out / METRICS_NAME).read_text())["val"]
    assert val["step"] == 2 and 0.0 <= val["mAP_2"] <= 1.0


@pytest.mark.slow
def test_merged_mask_cache_trains_with_grl_and_grg(tmp_path: Path) -> None:
    config = GTConfig(resolution=0.6, num_points=10, merged_mask=True)
    cache = write_road_cache(tmp_path / "merged", 4, seed=0, config=config)
    out = tmp_path / "run"
    assert train_mapgr.main(_args(cache, out, "--val-data", str(cache))) == 0
    state = torch.load(out / CHECKPOINT_NAME, weights_only=True)["model"]
    assert state["grl.0.cnn.4.weight"].shape[0] == 1  # one map channel, as the cached mask
    assert state["grg.0.embed_map.0.weight"].shape[1] == 1 * 25 * 13  # pooled 1-channel map


def _av2_like_cache(root: Path, num_samples: int) -> Path:
    """Road scenes recorded as dataset "av2" (ten frames per scene), for the AV2 protocol."""
    config = GTConfig(resolution=0.6, num_points=10)
    return write_road_cache(root, num_samples, 5, config, split="val", dataset="av2")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("extra", "frames", "interval"),
    [
        ((), 3, 4),  # AV2 protocol: every 4th frame of the split by timestamp (0, 4, 8)
        (("--val-interval", "1"), 12, 1),
        (("--val-interval", "4", "--val-interval-scope", "scene"), 4, 4),  # 0, 4, 8 | 10
    ],
)
def test_validation_follows_the_dataset_protocol_unless_told(
    mapgr_cache: Path, tmp_path: Path, extra: tuple[str, ...], frames: int, interval: int
) -> None:
    val = _av2_like_cache(tmp_path / "av2-val", 12)
    out = tmp_path / "run"
    assert train_mapgr.main([*_args(mapgr_cache, out, "--val-data", str(val)), *extra]) == 0
    (entry,) = json.loads((out / METRICS_NAME).read_text())["val"]
    assert entry["interval"] == interval and entry["num_samples"] == frames
    assert pq.read_table(out / entry["predictions"]).num_rows == frames


@pytest.mark.slow
def test_ordering_is_a_run_setting(
    mapgr_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert train_mapgr.main(_args(mapgr_cache, out, "--ordering", "full", "--steps", "4")) == 0
    config = json.loads((out / METRICS_NAME).read_text())["config"]
    assert config["ordering"] == "full"
    capsys.readouterr()
    assert train_mapgr.main([*_args(mapgr_cache, out, "--steps", "4"), "--resume"]) == 2
    assert "ordering = full" in capsys.readouterr().err
