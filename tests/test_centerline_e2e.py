"""Issue 15 end to end on a four-class cache: prepare_av2 with centerlines on synthetic AV2
logs with junctions -> train_mapgr 2 steps -> evaluate_map -> mapdata show."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cli.evaluate_map import main as evaluate_map
from mapdata.cli.inspect_cmd import main as inspect
from mapdata.cli.prepare_av2 import main as prepare_av2
from mapdata.cli.show import main as show
from mapdata.cli.train_mapgr import main as train_mapgr
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.types import ALL_CLASS_NAMES, CLASS_NAMES, MapClass
from mapdata.viz import GT_COLOURS

TINY = ["--embed-dims", "32", "--num-queries", "8", "--num-layers", "2", "--global-layers", "1"]


@pytest.mark.slow
def test_four_class_cache_prepare_train_evaluate_show(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "av2"
    for log_id, seed in (("log-a", 1), ("log-b", 2)):
        write_av2_log(
            root / "val", SyntheticAv2Log(log_id, seed=seed, num_sweeps=4, junctions=True)
        )
    cache = tmp_path / "cache"
    argv = ["--root", str(root), "--split", "val", "--out", str(cache), "--workers", "1"]
    assert prepare_av2([*argv, "--classes", ",".join(ALL_CLASS_NAMES)]) == 0

    # The cache has the four classes, centerline instances, and a lit fourth mask channel.
    reader = MapCache(cache, with_mask=True)
    assert reader.config.classes == ALL_CLASS_NAMES
    samples = list(reader)
    assert len(samples) == 8
    lanes = sum(int(np.count_nonzero(s.instance_class == MapClass.CENTERLINE)) for s in samples)
    assert lanes > 0, "no class-3 instance in the prepared cache"
    assert all(s.mask.shape[0] == 4 for s in samples)
    assert any(s.mask[MapClass.CENTERLINE].any() for s in samples)
    capsys.readouterr()
    assert inspect([str(cache)]) == 0
    assert f"{lanes} centerline)" in capsys.readouterr().out

    run = tmp_path / "run"
    train = ["--data", str(cache), "--val-data", str(cache), "--out", str(run), "--steps", "2"]
    assert train_mapgr([*train, *TINY, "--grl-hidden", "64", "--threads", "1", "--quiet"]) == 0
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["config"]["model"]["num_classes"] == 4
    predictions = run / metrics["val"][-1]["predictions"]

    result = tmp_path / "ap.json"
    # Every frame (AV2's default is its protocol's every 4th): all 8 are scored.
    gt_pred = ["--gt", str(cache), "--pred", str(predictions), "--interval", "1"]
    assert evaluate_map([*gt_pred, "--json", str(result)]) == 0
    ap = json.loads(result.read_text())
    assert list(ap["ap"]) == list(ALL_CLASS_NAMES) and ap["num_samples"] == 8
    assert sorted(ap["ap"]) == sorted(metrics["val"][-1]["ap"])
    three = tmp_path / "ap3.json"
    assert evaluate_map([*gt_pred, "--json", str(three), "--classes", ",".join(CLASS_NAMES)]) == 0
    assert list(json.loads(three.read_text())["ap"]) == list(CLASS_NAMES)

    index = next(i for i, s in enumerate(samples) if MapClass.CENTERLINE in s.instance_class)
    picture = tmp_path / "show.png"
    shown = [str(cache), "--index", str(index), "--pred", str(predictions)]
    assert show([*shown, "--out", str(picture), "--score-threshold", "0"]) == 0
    image = cv2.imread(str(picture))[..., ::-1]
    purple = np.all(image == np.asarray(GT_COLOURS[MapClass.CENTERLINE], np.uint8), axis=-1)
    assert purple.sum() > 200  # the centerlines, and their legend entry
