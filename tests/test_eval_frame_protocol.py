"""The default frame interval of `evaluate_map` and `train_mapgr`'s validation: the GT cache's
dataset protocol (AV2 every 4th frame of the split sorted by time, nuScenes every frame)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapdata.cache.reader import MapCache
from mapdata.cli.evaluate_map import main as evaluate_main
from mapdata.cli.import_maptr_results import main as import_main
from mapdata.eval.frame_protocol import frame_selection, protocol_interval
from tests.maptr_caches import write_av2_cache, write_nuscenes_cache
from tests.test_maptr_results import gt_as_results


@pytest.fixture(scope="module")
def caches(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("protocol")
    return {"nuscenes": write_nuscenes_cache(root), "av2": write_av2_cache(root)}


def test_protocol_intervals_come_from_the_profiles(caches: dict[str, Path]) -> None:
    assert protocol_interval("av2") == 4 and protocol_interval("nuscenes") == 1
    assert protocol_interval("synthetic") == 1  # no profile: every frame
    av2 = frame_selection(caches["av2"], None)
    assert av2.interval == 4 and av2.line.startswith("scoring every 4th frame (av2 protocol")
    assert frame_selection(caches["av2"], 1).interval == 1
    assert "--interval 1" in frame_selection(caches["av2"], 1).line
    assert frame_selection(caches["nuscenes"], None).interval == 1


@pytest.mark.parametrize(
    ("dataset", "argv", "interval"),
    [
        ("av2", [], 4),
        ("av2", ["--interval", "1"], 1),
        ("nuscenes", [], 1),
    ],
)
def test_evaluate_map_scores_the_protocols_frames_by_default(
    caches: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    dataset: str,
    argv: list[str],
    interval: int,
) -> None:
    gt_dir = caches[dataset]
    results = tmp_path / "results.json"
    results.write_text(json.dumps(gt_as_results(gt_dir)))
    pred = tmp_path / "pred.parquet"
    assert import_main(["--results", str(results), "--gt", str(gt_dir), "--out", str(pred)]) == 0
    out_json = tmp_path / "ap.json"
    capsys.readouterr()
    code = evaluate_main(["--gt", str(gt_dir), "--pred", str(pred), "--json", str(out_json), *argv])
    assert code == 0
    err = capsys.readouterr().err
    which = "every frame" if interval == 1 else f"every {interval}th frame"
    assert f"evaluate_map: scoring {which} (" in err
    expected = len(MapCache(gt_dir, interval=interval))
    assert json.loads(out_json.read_text())["num_samples"] == expected
    assert interval == 1 or expected < len(MapCache(gt_dir))
