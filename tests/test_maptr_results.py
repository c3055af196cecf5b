"""import_maptr_results: MapTR result JSON -> predictions Parquet -> evaluate_map, and bad files."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cache.writer import CacheWriter
from mapdata.cli.evaluate_map import main as evaluate_main
from mapdata.cli.import_maptr_results import main as import_main
from mapdata.compat import MapTRInstanceLines
from mapdata.compat.maptr_results import gt_frame_from_maptr, sample_id_of_token
from mapdata.converters.registry import get_profile
from mapdata.eval.predictions import read_predictions
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import ALL_CLASS_NAMES, CLASS_NAMES, GTConfig, MapClass
from tests.maptr_caches import write_av2_cache, write_nuscenes_cache


@pytest.fixture(scope="module")
def caches(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("maptr_results")
    return {"nuscenes": write_nuscenes_cache(root), "av2": write_av2_cache(root)}


def token_of(dataset: str, scene_id: str, timestamp_ns: int, sample_id: str) -> str:
    """The baseline's sample token: nuScenes' own; AV2 `log_id + '_' + str(ts)`."""
    return f"{scene_id}_{timestamp_ns}" if dataset == "av2" else sample_id


def gt_as_results(cache_dir: Path) -> dict[str, Any]:
    """The cache's GT as a MapTR result JSON: per sample, its instances' vertices in MapTR
    axes (as the baseline's `_format_gt` lists `gt_vec.coords`), score 1."""
    cache = MapCache(cache_dir)
    dataset = cache.manifest["dataset"]
    results = []
    for sample in cache:
        lines = MapTRInstanceLines.from_sample(sample, cache.config)
        vectors = []
        for line, label in zip(lines.instance_list, lines.instance_labels, strict=True):
            pts = [list(point) for point in line.coords]
            vectors.append(
                dict(
                    pts=pts,
                    pts_num=len(pts),
                    cls_name=CLASS_NAMES[label],
                    type=label,
                    confidence_level=1.0,
                )
            )
        token = token_of(dataset, sample.scene_id, sample.timestamp_ns, sample.sample_id)
        results.append(dict(sample_token=token, vectors=vectors))
    return {"meta": {"use_camera": True}, "results": results}


@pytest.mark.parametrize("dataset", ["nuscenes", "av2"])
def test_gt_round_trip_scores_map_1(
    caches: dict[str, Path], dataset: str, tmp_path: Path, capsys
) -> None:
    gt_dir = caches[dataset]
    results = tmp_path / "results.json"
    results.write_text(json.dumps(gt_as_results(gt_dir)))
    pred = tmp_path / "pred.parquet"
    assert import_main(["--results", str(results), "--gt", str(gt_dir), "--out", str(pred)]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    cache = MapCache(gt_dir)
    dims = 3 if dataset == "av2" else 2  # the baseline's AV2 annotation keeps z
    assert summary.startswith(f"imported {len(cache)} samples")
    assert f"({dataset}, {dims}D points)" in summary
    # The imported polylines are the cache's, back in its GT frame (z kept for AV2).
    imported = read_predictions(pred)
    assert list(imported) == cache.sample_ids
    total = 0
    for sample in cache:
        classes, scores, polylines = imported[sample.sample_id]
        order = np.argsort(sample.instance_class, kind="stable")
        assert classes.tolist() == sample.instance_class[order].tolist()
        assert (scores == 1.0).all()
        for line, row in zip(polylines, order, strict=True):
            np.testing.assert_allclose(line, sample.instance_polyline[row][:, :dims], atol=1e-5)
        total += len(classes)
    assert total > 20
    out_json = tmp_path / "ap.json"
    argv = ["--gt", str(gt_dir), "--pred", str(pred), "--json", str(out_json)]
    assert evaluate_main(argv) == 0
    ap = json.loads(out_json.read_text())
    scored = MapCache(gt_dir, interval=get_profile(dataset).eval_interval)  # the protocol's
    assert ap["mAP_1"] == 1.0 and ap["mAP_2"] == 1.0 and ap["num_samples"] == len(scored)
    assert ap["dims"] == dims


def test_axes_and_tokens_hand_examples() -> None:
    # 10 m forward, 2 m left is (x right, y forward) = (-2, 10) in nuScenes' MapTR axes.
    assert gt_frame_from_maptr("nuscenes", np.array([[-2.0, 10.0]])).tolist() == [[10.0, 2.0]]
    assert gt_frame_from_maptr("av2", np.array([[10.0, 2.0, 0.5]])).tolist() == [[10.0, 2.0, 0.5]]
    assert gt_frame_from_maptr("nuscenes", np.array([[-2.0, 10.0, 0.5]])).tolist() == [
        [10.0, 2.0, 0.5]
    ]
    log = "7fab2350-2c8b-3a8e-8b58-3d7ad8bbc3e9"
    assert sample_id_of_token("av2", f"{log}_315966265259836000") == f"{log}/315966265259836000"
    assert sample_id_of_token("nuscenes", "ca9a282c9e77460f8360f564131a8af5") == (
        "ca9a282c9e77460f8360f564131a8af5"
    )
    with pytest.raises(ValueError, match="log_id"):
        sample_id_of_token("av2", f"{log}/315966265259836000")


def _first_vector(document: dict[str, Any]) -> dict[str, Any]:
    return next(r for r in document["results"] if r["vectors"])["vectors"][0]


def _break(document: dict[str, Any], how: str) -> str:
    """Apply one defect; return the text the error message must contain."""
    records = document["results"]
    if how == "no results":
        document.pop("results")
        return "'results' list"
    if how == "unknown token":
        records[1]["sample_token"] = "not-a-sample"
        return "results[1]"
    if how == "duplicate":
        records.append(copy.deepcopy(records[0]))
        return "a second record"
    vector = _first_vector(document)
    if how == "one point":
        vector["pts"] = vector["pts"][:1]
        vector["pts_num"] = 1
        return "needs >= 2"
    if how == "nan":
        vector["pts"][0][0] = float("nan")
        return "non-finite"
    if how == "pts_num":
        vector["pts_num"] = 999
        return "'pts_num' is 999"
    if how == "score":
        vector.pop("confidence_level")
        return "confidence_level"
    if how == "class":
        vector["cls_name"] = "centerline"
        return "--skip-unknown-classes"
    raise AssertionError(how)


DEFECTS = [
    "no results",
    "unknown token",
    "duplicate",
    "one point",
    "nan",
    "pts_num",
    "score",
    "class",
]


@pytest.mark.parametrize("how", DEFECTS)
def test_bad_results_exit_2_naming_file_and_record(
    caches: dict[str, Path], tmp_path: Path, capsys, how: str
) -> None:
    gt_dir = caches["av2"]
    document = gt_as_results(gt_dir)
    expected = _break(document, how)
    results = tmp_path / "bad.json"
    results.write_text(json.dumps(document))
    pred = tmp_path / "pred.parquet"
    assert import_main(["--results", str(results), "--gt", str(gt_dir), "--out", str(pred)]) == 2
    error = capsys.readouterr().err
    assert str(results) in error and expected in error
    if how not in ("no results",):
        assert "results[" in error
    assert not pred.exists()


def test_malformed_json_and_skipped_classes_are_reported(
    caches: dict[str, Path], tmp_path: Path, capsys
) -> None:
    gt_dir = caches["nuscenes"]
    results = tmp_path / "results.json"
    results.write_text('{"results": [')
    pred = tmp_path / "pred.parquet"
    argv = ["--results", str(results), "--gt", str(gt_dir), "--out", str(pred)]
    assert import_main(argv) == 2
    assert "malformed JSON" in capsys.readouterr().err
    document = gt_as_results(gt_dir)
    _first_vector(document)["cls_name"] = "centerline"
    document["results"] = document["results"][:-1]  # one GT sample without a record
    results.write_text(json.dumps(document))
    assert import_main([*argv, "--skip-unknown-classes"]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    assert "skipped 1 predictions (centerline: 1)" in summary
    assert "1 GT samples without a result record" in summary


def test_centerlines_import_as_class_3_into_a_four_class_cache(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """MapTRv2's centerline (`cls_name` "centerline" or `type` 3) is our class 3 when the GT
    cache has it; the round trip then scores mAP 1 over the four classes."""
    config = GTConfig(classes=ALL_CLASS_NAMES)
    gt_dir = tmp_path / "av2-four"
    samples = synthetic_samples(3, config, seed=4, dataset="av2", counts=(2, 1, 1, 2))
    with CacheWriter(gt_dir, config, "av2", "val") as writer:
        for sample in samples:
            writer.add(sample)
    results = []
    for sample in samples:
        vectors = []
        for index, (label, line) in enumerate(
            zip(sample.instance_class.tolist(), sample.instance_polyline, strict=True)
        ):
            vector = dict(pts=line.tolist(), type=label, confidence_level=0.8)
            if index % 2:  # the other half by `type` alone
                vector["cls_name"] = ALL_CLASS_NAMES[label]
            vectors.append(vector)
        token = f"{sample.scene_id}_{sample.timestamp_ns}"
        results.append(dict(sample_token=token, vectors=vectors))
    document = tmp_path / "results.json"
    document.write_text(json.dumps({"results": results}))
    pred = tmp_path / "pred.parquet"
    assert import_main(["--results", str(document), "--gt", str(gt_dir), "--out", str(pred)]) == 0
    imported = read_predictions(pred)
    for sample in samples:
        assert imported[sample.sample_id][0].tolist() == sample.instance_class.tolist()
    assert sample.instance_class.tolist().count(MapClass.CENTERLINE) == 2
    out_json = tmp_path / "ap.json"
    assert evaluate_main(["--gt", str(gt_dir), "--pred", str(pred), "--json", str(out_json)]) == 0
    ap = json.loads(out_json.read_text())
    assert list(ap["ap"]) == list(ALL_CLASS_NAMES) and ap["mAP_1"] == 1.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("pts", 1e39),
        ("pts", -1e39),
        ("pts", float("nan")),
        ("confidence_level", 1e39),
        ("confidence_level", float("nan")),
    ],
)
def test_values_outside_float32_exit_2_naming_file_sample_and_field(
    caches: dict[str, Path], tmp_path: Path, field: str, value: float
) -> None:
    """1e39 is finite in the JSON (float64) but inf in the predictions file's float32: refused
    like NaN, with exit 2 and a message naming the file, the sample and the field (issue 22).
    A real subprocess, as a user runs it."""
    gt_dir = caches["av2"]
    document = gt_as_results(gt_dir)
    record = next(r for r in document["results"] if r["vectors"])
    vector = record["vectors"][0]
    if field == "pts":
        vector["pts"][1][0] = value
    else:
        vector["confidence_level"] = value
    results = tmp_path / "huge.json"
    results.write_text(json.dumps(document))
    pred = tmp_path / "pred.parquet"
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "mapdata.cli.import_maptr_results",
            "--results",
            str(results),
            "--gt",
            str(gt_dir),
            "--out",
            str(pred),
        ],
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
        capture_output=True,
        text=True,
        check=False,
    )
    assert completed.returncode == 2, completed.stderr
    error = completed.stderr.strip().splitlines()[-1]
    assert error.startswith("import_maptr_results: bad input:")
    assert str(results) in error and record["sample_token"] in error and f"'{field}'" in error
    assert "Traceback" not in completed.stderr
    assert not pred.exists()


def test_mixed_2d_and_3d_points_are_refused(
    caches: dict[str, Path], tmp_path: Path, capsys
) -> None:
    gt_dir = caches["av2"]
    document = gt_as_results(gt_dir)
    vectors = [v for r in document["results"] for v in r["vectors"]]
    vectors[1]["pts"] = [point[:2] for point in vectors[1]["pts"]]
    results = tmp_path / "mixed.json"
    results.write_text(json.dumps(document))
    pred = tmp_path / "pred.parquet"
    assert import_main(["--results", str(results), "--gt", str(gt_dir), "--out", str(pred)]) == 2
    error = capsys.readouterr().err
    assert "2 coordinates per point" in error and "all 2D or all 3D" in error
    assert not pred.exists()


def test_3d_results_with_z_errors_score_in_3d(
    caches: dict[str, Path], tmp_path: Path, capsys
) -> None:
    """The AV2 GT as results with z shifted by 1.2 m: imported as 3D, `evaluate_map` scores
    in 3D by default (a 1.2 m CD: no TP at 0.2 / 0.5 / 1.0 m), 2D with --dims 2 (mAP 1)."""
    gt_dir = caches["av2"]
    document = gt_as_results(gt_dir)
    for record in document["results"]:
        for vector in record["vectors"]:
            vector["pts"] = [[x, y, z + 1.2] for x, y, z in vector["pts"]]
    results = tmp_path / "results.json"
    results.write_text(json.dumps(document))
    pred = tmp_path / "pred.parquet"
    assert import_main(["--results", str(results), "--gt", str(gt_dir), "--out", str(pred)]) == 0
    assert "3D points" in capsys.readouterr().out
    out_json = tmp_path / "ap.json"
    base = ["--gt", str(gt_dir), "--pred", str(pred), "--json", str(out_json)]
    assert evaluate_main(base) == 0
    three = json.loads(out_json.read_text())
    assert "scoring in 3D (x, y, z)" in capsys.readouterr().err
    assert three["dims"] == 3 and three["mAP_1"] == 0.0
    assert all(per["1.5"] == 1.0 for per in three["ap"].values())
    assert evaluate_main([*base, "--dims", "2"]) == 0
    two = json.loads(out_json.read_text())
    assert two["dims"] == 2 and two["mAP_1"] == 1.0
