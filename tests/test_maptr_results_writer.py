"""`write_maptr_results`: mapdata predictions as a MapTR result JSON, and back unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.compat.maptr_results import import_maptr_results
from mapdata.compat.maptr_results_writer import maptr_token, write_maptr_results
from tests.maptr_caches import write_av2_cache, write_nuscenes_cache


@pytest.fixture(scope="module")
def caches(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("maptr_results_writer")
    return {"nuscenes": write_nuscenes_cache(root), "av2": write_av2_cache(root)}


def noisy_predictions(cache: MapCache, seed: int) -> dict:
    """Per sample: its GT lines shifted by noise, as predictions with random scores."""
    rng = np.random.default_rng(seed)
    predictions = {}
    for sample in cache:
        lines = [
            (np.asarray(line)[:, :2] + rng.normal(0.0, 0.3, 2)).astype(np.float32)
            for line in sample.instance_polyline
        ]
        scores = rng.uniform(0.0, 1.0, len(lines)).astype(np.float32)
        predictions[sample.sample_id] = (np.asarray(sample.instance_class), scores, lines)
    return predictions


@pytest.mark.parametrize("dataset", ["nuscenes", "av2"])
def test_written_results_import_back_to_the_same_predictions(
    caches: dict[str, Path], tmp_path: Path, dataset: str
) -> None:
    cache = MapCache(caches[dataset])
    predictions = noisy_predictions(cache, seed=1)
    path = write_maptr_results(tmp_path / "results.json", predictions, dataset, cache.config)
    document = json.loads(path.read_text())
    tokens = [record["sample_token"] for record in document["results"]]
    assert tokens == [maptr_token(dataset, sample_id) for sample_id in predictions]
    if dataset == "av2":
        assert all("/" not in token and "_" in token for token in tokens)
    back = import_maptr_results(path, caches[dataset]).predictions
    assert list(back) == list(predictions)
    for sample_id, (classes, scores, lines) in predictions.items():
        got_classes, got_scores, got_lines = back[sample_id]
        np.testing.assert_array_equal(got_classes, classes)
        np.testing.assert_array_equal(np.asarray(got_scores, np.float32), scores)
        for got, want in zip(got_lines, lines, strict=True):
            np.testing.assert_array_equal(np.asarray(got, np.float32), want)


def test_nuscenes_points_are_in_maptr_axes(caches: dict[str, Path], tmp_path: Path) -> None:
    cache = MapCache(caches["nuscenes"])
    sample_id = cache.sample_ids[0]
    line = np.array([[10.0, 2.0], [20.0, -3.0]], np.float32)  # x forward, y left
    predictions = {sample_id: (np.array([0], np.int8), np.array([0.5], np.float32), [line])}
    path = write_maptr_results(tmp_path / "r.json", predictions, "nuscenes", cache.config)
    vector = json.loads(path.read_text())["results"][0]["vectors"][0]
    assert vector["pts"] == [[-2.0, 10.0], [3.0, 20.0]]  # MapTR nuScenes: x right, y forward
    assert (vector["cls_name"], vector["type"], vector["pts_num"]) == ("divider", 0, 2)
