"""`evaluate_map` end to end: a real cache of our own frames, a predictions file, table, JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.writer import CacheWriter
from mapdata.cli.evaluate_map import main
from mapdata.errors import InputError
from mapdata.eval.gt import load_gt
from mapdata.eval.predictions import write_predictions
from mapdata.sample import make_sample
from mapdata.types import GTConfig, MapClass, MapInstance


def line(y: float) -> np.ndarray:
    return np.array([[-10.0, y, 0.0], [0.0, y, 0.0], [10.0, y, 0.0]])


GT_FRAMES = {
    "scene-1/100": (np.array([0, 1, 2], np.int8), [line(0.0), line(5.0), line(10.0)]),
    "scene-1/200": (np.array([0, 2], np.int8), [line(-3.0), line(8.0)]),
}


def write_cache(directory: Path, frames: dict, shard_size: int = 1) -> Path:
    """A real cache of our own frames: make_sample + CacheWriter, one sample per shard."""
    config = GTConfig()
    with CacheWriter(directory, config, "synthetic", "val", shard_size=shard_size) as writer:
        for index, (sample_id, (classes, lines)) in enumerate(frames.items()):
            instances = [
                MapInstance(MapClass(int(c)), p, closed=False)
                for c, p in zip(classes, lines, strict=True)
            ]
            writer.add(
                make_sample(
                    sample_id=sample_id,
                    dataset="synthetic",
                    split="val",
                    scene_id="scene-1",
                    location="nowhere",
                    timestamp_ns=index * 100_000_000,
                    ego2global=np.eye(4),
                    lidar2ego=np.eye(4),
                    cameras=[],
                    instances=instances,
                    config=config,
                )
            )
    return directory


def predictions(shift: float) -> dict:
    return {
        sid: (
            classes,
            np.linspace(0.9, 0.5, len(classes)),
            [p[:, :2] + [0.0, shift] for p in lines],
        )
        for sid, (classes, lines) in GT_FRAMES.items()
    }


def test_load_gt_reads_classes_and_xy(tmp_path: Path) -> None:
    gt = load_gt(write_cache(tmp_path / "cache", GT_FRAMES))
    assert list(gt) == list(GT_FRAMES)
    classes, lines = gt["scene-1/200"]
    np.testing.assert_array_equal(classes, [0, 2])
    np.testing.assert_array_equal(lines[1], line(8.0)[:, :2])
    with pytest.raises(InputError, match=r"no manifest\.json"):
        load_gt(tmp_path / "nowhere")
    # Every 2nd frame of each scene, as the AV2 baseline validates on every 4th.
    assert list(load_gt(tmp_path / "cache", interval=2)) == ["scene-1/100"]


def test_cli_prints_table_and_writes_json(tmp_path: Path, repo_root: Path) -> None:
    cache = write_cache(tmp_path / "cache", GT_FRAMES)
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, predictions(shift=0.7))
    out = tmp_path / "result.json"
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "mapdata.cli.evaluate_map",
            "--gt",
            str(cache),
            "--pred",
            str(pred),
            "--json",
            str(out),
        ],
        env={**os.environ, "PYTHONPATH": str(repo_root)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert completed.returncode == 0, completed.stderr
    assert "mAP_2" in completed.stdout
    assert "divider" in completed.stdout
    result = json.loads(out.read_text())
    assert set(result) == {"ap", "mAP_1", "mAP_2", "num_samples", "dims", "protocol"}
    assert result["protocol"]["name"] == "maptr"
    assert result["num_samples"] == 2 and result["dims"] == 2
    assert "scoring in 2D (x, y): 2D predictions on a 2D GT cache (z = 0)" in completed.stderr
    # A 0.7 m shift: a TP at 1.0 and 1.5 only, for every class.
    for per_threshold in result["ap"].values():
        assert per_threshold == {"0.2": 0.0, "0.5": 0.0, "1.0": 1.0, "1.5": 1.0}
    assert result["mAP_2"] == pytest.approx(2 / 3)


def test_cli_thresholds_option_and_workers(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cache = write_cache(tmp_path / "cache", GT_FRAMES)
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, predictions(shift=0.0))
    out = tmp_path / "r.json"
    argv = [
        "--gt",
        str(cache),
        "--pred",
        str(pred),
        "--thresholds",
        "0.5,1,1.5",
        "--json",
        str(out),
    ]
    assert main([*argv, "--workers", "2"]) == 0
    result = json.loads(out.read_text())
    assert list(result["ap"]["boundary"]) == ["0.5", "1.0", "1.5"]
    assert result["mAP_1"] == 1.0
    assert "AP@1.0" in capsys.readouterr().out


def test_cli_bad_input_exits_2_naming_file_and_sample(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    cache = write_cache(tmp_path / "cache", GT_FRAMES)
    pred = tmp_path / "pred.parquet"
    write_predictions(
        pred, {**predictions(0.0), "ghost": (np.array([0]), np.array([0.5]), [line(0)[:, :2]])}
    )
    assert main(["--gt", str(cache), "--pred", str(pred)]) == 2
    error = capsys.readouterr().err
    assert "ghost" in error
    assert str(pred) in error
    assert main(["--gt", str(tmp_path / "missing"), "--pred", str(pred)]) == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["--gt", str(cache), "--pred", str(pred), "--thresholds", "0.5,x"])
    assert exit_info.value.code == 2


def test_empty_cache_loads_as_no_frames(tmp_path: Path) -> None:
    assert load_gt(write_cache(tmp_path / "empty", {})) == {}


def test_cli_unwritable_json_exits_2_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """A --json that cannot be written (a directory, a file in a missing directory) is a bad
    argument: exit 2 with one line, before anything is evaluated (issue 22)."""
    cache = write_cache(tmp_path / "cache", GT_FRAMES)
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, predictions(shift=0.0))
    missing = tmp_path / "no-such-dir" / "r.json"
    for out, problem in (
        (missing, f"directory {missing.parent} does not exist"),
        (tmp_path, "is a directory"),
    ):
        assert main(["--gt", str(cache), "--pred", str(pred), "--json", str(out)]) == 2
        captured = capsys.readouterr()
        assert captured.err == f"evaluate_map: bad --json {out}: {problem}\n"
        assert captured.out == ""  # no table: nothing was evaluated
    assert main(["--gt", str(cache), "--pred", str(pred), "--workers", "0"]) == 2


# Two scenes of 6 and 5 frames, interleaved in time (frame counts not multiples of 4).
SCENE_FRAMES = {
    f"{scene}/{stamp}": (scene, stamp)
    for scene, first, count in (("log-a", 0, 6), ("log-b", 5, 5))
    for stamp in range(first * 10**8, (first + 10 * count) * 10**8, 10**9)
}


def write_scenes_cache(directory: Path) -> Path:
    """A cache of SCENE_FRAMES, one divider per frame."""
    config = GTConfig()
    with CacheWriter(directory, config, "synthetic", "val", shard_size=4) as writer:
        for sample_id, (scene, stamp) in SCENE_FRAMES.items():
            writer.add(
                make_sample(
                    sample_id=sample_id,
                    dataset="synthetic",
                    split="val",
                    scene_id=scene,
                    location="nowhere",
                    timestamp_ns=stamp,
                    ego2global=np.eye(4),
                    lidar2ego=np.eye(4),
                    cameras=[],
                    instances=[MapInstance(MapClass.DIVIDER, line(1.0))],
                    config=config,
                )
            )
    return directory


def test_interval_default_is_the_baselines_global_selection(tmp_path: Path) -> None:
    """MapTRv2 validates AV2 on sorted(all frames, by timestamp)[::4]; per scene differs."""
    cache = write_scenes_cache(tmp_path / "cache")
    by_time = sorted(SCENE_FRAMES, key=lambda sid: SCENE_FRAMES[sid][1])
    assert sorted(load_gt(cache, interval=4)) == sorted(by_time[::4])
    assert sorted(load_gt(cache, interval=4)) == ["log-a/0", "log-a/2000000000", "log-a/4000000000"]
    per_scene = sorted(["log-a/0", "log-a/4000000000", "log-b/500000000", "log-b/4500000000"])
    assert sorted(load_gt(cache, interval=4, interval_scope="scene")) == per_scene


def _predict(sample_ids: list[str]) -> dict:
    return {sid: (np.array([0]), np.array([0.9]), [line(1.0)[:, :2]]) for sid in sample_ids}


def test_cli_ignores_predictions_outside_the_selection_with_a_note(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    cache = write_scenes_cache(tmp_path / "cache")
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, _predict(list(SCENE_FRAMES)))  # every frame of the split
    out = tmp_path / "r.json"
    argv = ["--gt", str(cache), "--pred", str(pred), "--interval", "4", "--json", str(out)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert (
        "ignored the predictions of 8 frames outside the --interval 4 --interval-scope split"
        in (captured.err)
    )
    assert "warning" not in captured.err
    result = json.loads(out.read_text())
    assert result["num_samples"] == 3 and result["ap"]["divider"]["0.5"] == 1.0
    assert main([*argv, "--interval-scope", "scene"]) == 0
    assert "ignored the predictions of 7 frames" in capsys.readouterr().err
    assert json.loads(out.read_text())["num_samples"] == 4


def test_cli_warns_with_the_count_of_gt_frames_without_predictions(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    cache = write_scenes_cache(tmp_path / "cache")
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, _predict(["log-a/0", "log-b/500000000"]))
    assert main(["--gt", str(cache), "--pred", str(pred)]) == 0
    err = capsys.readouterr().err
    assert "warning: 9 of 11 GT frames have no predictions; their GT counts as missed" in err


def test_cli_empty_gt_cache_or_zero_row_predictions_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    empty_cache = write_cache(tmp_path / "empty", {})
    cache = write_cache(tmp_path / "cache", GT_FRAMES)
    pred, no_rows = tmp_path / "pred.parquet", tmp_path / "none.parquet"
    write_predictions(pred, predictions(0.0))
    write_predictions(no_rows, {})
    assert main(["--gt", str(empty_cache), "--pred", str(pred)]) == 2
    err = capsys.readouterr().err
    assert str(empty_cache) in err and "holds no frames" in err
    assert main(["--gt", str(cache), "--pred", str(no_rows)]) == 2
    err = capsys.readouterr().err
    assert str(no_rows) in err and "no rows" in err
