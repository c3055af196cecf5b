"""`evaluate_map --protocol maptr|streammapnet` and `--raster-iou` against literal
transcriptions of StreamMapNet's evaluation (tests/reference/streammapnet_eval.py), and the
maptr protocol's output pinned to what it gave before protocols existed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings

from mapdata.cache.reader import MapCache
from mapdata.cli.evaluate_map import main
from mapdata.eval import evaluate
from mapdata.eval.gt import load_gt
from mapdata.eval.predictions import read_predictions, write_predictions
from mapdata.eval.protocol import ProtocolError, load_protocol
from mapdata.eval.raster_iou import prediction_mask
from mapdata.types import ALL_CLASS_NAMES, GTConfig
from tests.eval_jobs import noisy_predictions, write_job_cache
from tests.reference.streammapnet_eval import (
    CAT2ID,
    raster_evaluate,
    reference_evaluate_streammapnet,
)
from tests.test_eval_crosscheck import scenes

# `evaluate_map` on the job below (write_job_cache(GTConfig()), noisy_predictions) at the commit
# before protocols (7e09c55): the maptr protocol must keep giving these floats.
PINNED_MAPTR = {
    "ap": {
        "divider": {
            "0.2": 0.05154645191409898,
            "0.5": 0.32706662210338683,
            "1.0": 0.5646154881174996,
            "1.5": 0.6109445103773471,
        },
        "ped_crossing": {
            "0.2": 0.015151515151515152,
            "0.5": 0.2619047619047619,
            "1.0": 0.3941077441077441,
            "1.5": 0.4728324915824915,
        },
        "boundary": {
            "0.2": 0.05863130795926495,
            "0.5": 0.2985893934818665,
            "1.0": 0.48910297438523237,
            "1.5": 0.48910297438523237,
        },
    },
    "mAP_1": 0.27341291768059667,
    "mAP_2": 0.43425188449395136,
    "num_samples": 12,
    "dims": 2,
}


def job(directory: Path, config: GTConfig) -> tuple[Path, Path]:
    cache = directory / "cache"
    samples = write_job_cache(cache, config)
    pred = directory / "pred.parquet"
    write_predictions(pred, noisy_predictions(samples))
    return cache, pred


def run(cache: Path, pred: Path, out: Path, *options: str) -> dict:
    assert main(["--gt", str(cache), "--pred", str(pred), "--json", str(out), *options]) == 0
    return json.loads(out.read_text())


def test_maptr_protocol_output_is_unchanged(tmp_path: Path) -> None:
    cache, pred = job(tmp_path, GTConfig())
    default = run(cache, pred, tmp_path / "default.json")
    named = run(cache, pred, tmp_path / "maptr.json", "--protocol", "maptr")
    assert default == named
    protocol = default.pop("protocol")
    assert default == PINNED_MAPTR
    assert protocol == {
        "name": "maptr",
        "version": 1,
        "num_points": 100,
        "mean_aps": {"mAP_1": [0.2, 0.5, 1.0], "mAP_2": [0.5, 1.0, 1.5]},
    }


@pytest.mark.parametrize(
    ("roi", "resolution", "thresholds"),
    [
        ((-30.0, -15.0, 30.0, 15.0), 0.3, ("0.5", "1.0", "1.5")),
        ((-50.0, -25.0, 50.0, 25.0), 0.5, ("1.0", "1.5", "2.0")),
    ],
)
def test_streammapnet_protocol_equals_its_reference(
    tmp_path: Path, roi: tuple, resolution: float, thresholds: tuple
) -> None:
    cache, pred = job(tmp_path, GTConfig(roi=roi, resolution=resolution))
    result = run(cache, pred, tmp_path / "out.json", "--protocol", "streammapnet")
    reference = reference_evaluate_streammapnet(
        load_gt(cache), read_predictions(pred), (roi[2] - roi[0], roi[3] - roi[1])
    )
    assert set(result) == {"ap", "mAP", "num_samples", "dims", "protocol"}
    assert result["protocol"]["num_points"] == 200
    assert result["protocol"]["mean_aps"] == {"mAP": [float(t) for t in thresholds]}
    for name in CAT2ID:
        assert list(result["ap"][name]) == list(thresholds)
        for key in thresholds:
            assert result["ap"][name][key] == pytest.approx(reference["ap"][name][key], abs=1e-9)
    assert result["mAP"] == pytest.approx(reference["mAP"], abs=1e-9)
    assert 0.05 < result["mAP"] < 0.95  # a job where matching decides something


def test_streammapnet_differs_from_maptr_on_the_same_thresholds(tmp_path: Path) -> None:
    """200 points instead of 100 move some CDs: the APs at shared thresholds are not all
    equal (so the protocol is not the maptr code path under another name)."""
    cache, pred = job(tmp_path, GTConfig())
    maptr = run(cache, pred, tmp_path / "a.json", "--thresholds", "0.5,1.0,1.5")
    stream = run(cache, pred, tmp_path / "b.json", "--protocol", "streammapnet")
    pairs = [(maptr["ap"][n][k], stream["ap"][n][k]) for n in CAT2ID for k in ("0.5", "1.0")]
    assert any(a != b for a, b in pairs)
    assert "mAP_2" not in stream and "mAP" not in maptr


def test_streammapnet_refuses_a_roi_it_has_no_thresholds_for(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    cache, pred = job(tmp_path, GTConfig(roi=(-20.0, -10.0, 20.0, 10.0), resolution=0.5))
    assert main(["--gt", str(cache), "--pred", str(pred), "--protocol", "streammapnet"]) == 2
    err = capsys.readouterr().err
    assert "60 x 30 m and 100 x 50 m" in err and "this cache's ROI is 40 x 20 m" in err
    assert "Traceback" not in err
    # The maptr protocol has one threshold set for every ROI.
    assert main(["--gt", str(cache), "--pred", str(pred)]) == 0


def test_protocol_configs() -> None:
    stream = load_protocol("streammapnet")
    assert stream.source["commit"] == "4c7aaf42116461ad8a8b0f5cdc486903a7f15bb8"
    assert stream.scoring((-30, -15, 30, 15)).mean_aps == {"mAP": (0.5, 1.0, 1.5)}
    assert stream.scoring((-50, -25, 50, 25)).ap_thresholds == (1.0, 1.5, 2.0)
    with pytest.raises(ProtocolError, match="30 x 60 m"):
        stream.scoring((-15, -30, 15, 30))  # x by y: the transposed ROI is another ROI
    maptr = load_protocol("maptr").scoring((-50, -25, 50, 25))
    assert maptr.num_points == 100 and maptr.ap_thresholds == (0.2, 0.5, 1.0, 1.5)


@pytest.mark.parametrize("classes", [None, "divider,boundary"])
def test_raster_iou_equals_the_reference_rule(tmp_path: Path, classes: str | None) -> None:
    config = GTConfig()
    cache, pred = job(tmp_path, config)
    predictions = read_predictions(pred)
    missing = sorted(predictions)[3]  # a frame without predictions: an empty predicted mask
    del predictions[missing]
    write_predictions(pred, predictions)
    options = ["--raster-iou"] + ([] if classes is None else ["--classes", classes])
    result = run(cache, pred, tmp_path / "out.json", *options)
    names = list(ALL_CLASS_NAMES[:3]) if classes is None else classes.split(",")
    # The reference's inputs: per token the cached GT mask and the predictions drawn by
    # mapdata's rasterizer (channel = class id), restricted to the scored classes.
    channels = [ALL_CLASS_NAMES.index(n) for n in names]
    gts = {s.sample_id: s.mask[channels] for s in MapCache(cache, with_mask=True)}
    results = {
        token: {"semantic_mask": prediction_mask(frame, config, None)[channels]}
        for token, frame in predictions.items()
    }
    cat2id = {name: i for i, name in enumerate(names)}
    reference = raster_evaluate(gts, results, cat2id, (len(names), *config.raster_shape[1:]))
    assert list(result["raster_iou"]) == names
    for name in names:
        assert result["raster_iou"][name] == pytest.approx(reference[name], abs=1e-9)
        assert 0.05 < result["raster_iou"][name] < 0.95


def test_raster_min_score_draws_fewer_predictions(tmp_path: Path) -> None:
    cache, pred = job(tmp_path, GTConfig())
    every = run(cache, pred, tmp_path / "a.json", "--raster-iou")["raster_iou"]
    none = run(cache, pred, tmp_path / "b.json", "--raster-iou", "--raster-min-score", "2")
    assert all(v == 0.0 for v in none["raster_iou"].values())
    assert all(v > 0.0 for v in every.values())


def test_raster_iou_refuses_a_merged_mask_and_options_without_it(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    cache, pred = job(tmp_path, GTConfig(merged_mask=True))
    # Checked first: a missing predictions file is not even looked at.
    assert main(["--gt", str(cache), "--pred", str(tmp_path / "none"), "--raster-iou"]) == 2
    assert "one merged channel" in capsys.readouterr().err
    assert main(["--gt", str(cache), "--pred", str(pred), "--raster-min-score", "0.3"]) == 2
    assert "--raster-min-score needs --raster-iou" in capsys.readouterr().err
    samples = write_job_cache(tmp_path / "bare", GTConfig(), with_mask=False)
    write_predictions(pred, noisy_predictions(samples))
    assert main(["--gt", str(tmp_path / "bare"), "--pred", str(pred), "--raster-iou"]) == 2
    err = capsys.readouterr().err
    assert f"[{samples[0].sample_id}]: sample has no mask" in err and "Traceback" not in err


@pytest.mark.slow
@settings(max_examples=60, deadline=None, derandomize=True)
@given(scenes())
def test_streammapnet_fast_path_equals_reference_on_random_scenes(scene: tuple[dict, dict]) -> None:
    """The crosscheck's scenes (grid points, exact copies and offsets, CDs on the
    thresholds), with distinct scores: StreamMapNet breaks score ties by numpy's unstable
    argsort, an order no other implementation reproduces."""
    gt, pred = scene
    scores = np.concatenate([np.zeros(0), *(p[1] for p in pred.values())])
    assume(len(np.unique(scores)) == len(scores))
    scoring = load_protocol("streammapnet").scoring((-30.0, -15.0, 30.0, 15.0))
    fast = evaluate(gt, pred, scoring=scoring)
    reference = reference_evaluate_streammapnet(gt, pred, (60, 30))
    for name, per_threshold in reference["ap"].items():
        for key, value in per_threshold.items():
            assert abs(fast.ap[name][float(key)] - value) <= 1e-9, (name, key)
    assert abs(fast.mean_aps["mAP"] - reference["mAP"]) <= 1e-9
