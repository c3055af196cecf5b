"""3D scoring (the baseline's AV2 3D protocol) against the literal transcription of it.

An AV2-like cache with z (synthetic cache samples, dataset "av2") and 3D predictions with z
errors: `evaluate_map` equals `reference_evaluate(..., code_size=3)` (shapely's 3D
`interpolate` at 2D arc lengths, scipy's 3D `cdist`) to 1e-9, and 2D scoring of the same
predictions gives other numbers. Then the same property on hypothesis scenes, and the CLI's
choice of dims.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.cache.reader import MapCache
from mapdata.cache.writer import CacheWriter
from mapdata.cli.evaluate_map import main
from mapdata.errors import InputError
from mapdata.eval import evaluate, load_gt, read_predictions, write_predictions
from mapdata.eval.resample import resample_flat_coordinates
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig
from tests.reference.eval import reference_evaluate, reference_resample_3d


@pytest.fixture(scope="module")
def av2_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six AV2-like frames with z (about 0.3 m of height variation per line)."""
    directory = tmp_path_factory.mktemp("eval3d") / "av2-3d"
    config = GTConfig()
    samples = synthetic_samples(6, config, seed=21, dataset="av2", counts=(3, 1, 3), vertices=10)
    with CacheWriter(directory, config, "av2", "val") as writer:
        for sample in samples:
            writer.add(sample)
    return directory


def cache_gt(directory: Path) -> dict:
    """The cache's GT straight from its samples (x, y, z as stored), for the reference."""
    return {
        s.sample_id: (
            s.instance_class.astype(np.int64),
            [p.astype(np.float64) for p in s.instance_polyline],
        )
        for s in MapCache(directory)
    }


def predictions_with_z_errors(gt: dict, seed: int = 0) -> dict:
    """Per GT line, mostly one noisy 3D copy: x, y within ~0.3 m, z off by 0 to 1.4 m (so the
    3D CD crosses thresholds the 2D one does not); some wrong classes, duplicates, random lines."""
    rng = np.random.default_rng(seed)
    pred = {}
    for sample_id, (classes, lines) in gt.items():
        pred_classes, scores, polylines = [], [], []
        for class_id, line in zip(classes, lines, strict=True):
            if rng.random() < 0.15:
                continue
            copy = (
                line
                + np.concatenate([rng.normal(0, 0.15, 2), [rng.uniform(0.0, 1.4)]])
                + rng.normal(0, 0.05, line.shape)
            )
            pred_classes.append(int(class_id) if rng.random() > 0.1 else int(rng.integers(3)))
            scores.append(float(rng.choice([0.5, 0.8, rng.uniform()])))
            polylines.append(copy if rng.random() > 0.3 else copy[::-1].copy())
        for _ in range(3):
            start = rng.uniform((-30, -15, -1), (30, 15, 1))
            step = rng.normal(0, 1.0, 3) * (1.0, 1.0, 0.05)
            polylines.append(start + np.arange(8)[:, None] * step)
            pred_classes.append(int(rng.integers(3)))
            scores.append(float(rng.uniform(0, 0.5)))
        pred[sample_id] = (np.array(pred_classes), np.array(scores), polylines)
    return pred


def assert_equal_to_reference(result: dict, reference: dict) -> None:
    for name, per_threshold in reference["ap"].items():
        for key, value in per_threshold.items():
            assert abs(result["ap"][name][key] - value) <= 1e-9, (name, key)
    assert abs(result["mAP_1"] - reference["mAP_1"]) <= 1e-9
    assert abs(result["mAP_2"] - reference["mAP_2"]) <= 1e-9


def test_evaluate_map_scores_3d_as_the_baseline(
    av2_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt = cache_gt(av2_cache)
    pred_path = tmp_path / "pred3d.parquet"
    write_predictions(pred_path, predictions_with_z_errors(gt), dims=3)
    stored = read_predictions(pred_path)  # the float32 values evaluate_map sees
    assert all(line.shape[1] == 3 for _, _, lines in stored.values() for line in lines)

    out = tmp_path / "ap.json"
    every = ["--interval", "1"]  # every frame, as the reference scores them (AV2's protocol: 4th)
    assert main(["--gt", str(av2_cache), "--pred", str(pred_path), "--json", str(out), *every]) == 0
    captured = capsys.readouterr()
    assert "scoring in 3D (x, y, z): 3D predictions on a 3D GT cache" in captured.err
    assert "in 3D in" in captured.out.splitlines()[-1]
    three = json.loads(out.read_text())
    assert three["dims"] == 3
    reference_3d = reference_evaluate(gt, stored, code_size=3)
    assert_equal_to_reference(three, reference_3d)

    # The same predictions in 2D: the z errors no longer count, so the numbers differ.
    assert (
        main(
            [
                "--gt",
                str(av2_cache),
                "--pred",
                str(pred_path),
                "--json",
                str(out),
                "--dims",
                "2",
                *every,
            ]
        )
        == 0
    )
    two = json.loads(out.read_text())
    assert two["dims"] == 2
    assert_equal_to_reference(two, reference_evaluate(gt, stored, code_size=2))
    assert two["mAP_2"] > three["mAP_2"] + 0.05 and two["mAP_1"] > three["mAP_1"] + 0.05


def test_2d_predictions_on_a_3d_cache_score_in_2d_and_say_so(
    av2_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt = cache_gt(av2_cache)
    flat = {
        sid: (c, s, [line[:, :2] for line in lines])
        for sid, (c, s, lines) in predictions_with_z_errors(gt).items()
    }
    pred_path = tmp_path / "pred2d.parquet"
    write_predictions(pred_path, flat)
    out = tmp_path / "ap.json"
    assert main(["--gt", str(av2_cache), "--pred", str(pred_path), "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "scoring in 2D (x, y): 2D predictions on a 3D GT cache (z != 0)" in err
    assert "3D predictions would score in 3D" in err
    assert json.loads(out.read_text())["dims"] == 2
    assert main(["--gt", str(av2_cache), "--pred", str(pred_path), "--dims", "3"]) == 2
    assert "--dims 3 needs 3D predictions" in capsys.readouterr().err


def test_3d_predictions_on_a_2d_cache_score_in_2d_unless_asked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A nuScenes-like cache (z = 0): 3D predictions score in 2D by default (their z is
    ignored, as the baseline's 2D protocol does), in 3D against z = 0 with --dims 3."""
    config = GTConfig()
    directory = tmp_path / "flat"
    samples = synthetic_samples(
        2, config, seed=3, dataset="nuscenes", counts=(2, 1, 2), vertices=8, with_z=False
    )
    with CacheWriter(directory, config, "nuscenes", "val") as writer:
        for sample in samples:
            writer.add(sample)
    gt = cache_gt(directory)
    lifted = {
        sid: (c, np.ones(len(c)), [line + (0.0, 0.0, 2.0) for line in lines])
        for sid, (c, lines) in gt.items()
    }
    pred_path = tmp_path / "lifted.parquet"
    write_predictions(pred_path, lifted, dims=3)
    out = tmp_path / "ap.json"
    assert main(["--gt", str(directory), "--pred", str(pred_path), "--json", str(out)]) == 0
    assert "3D predictions on a 2D GT cache (z = 0), z of the predictions ignored" in (
        capsys.readouterr().err
    )
    assert json.loads(out.read_text())["mAP_1"] == 1.0
    assert (
        main(["--gt", str(directory), "--pred", str(pred_path), "--json", str(out), "--dims", "3"])
        == 0
    )
    result = json.loads(out.read_text())
    assert result["dims"] == 3 and result["mAP_2"] == 0.0  # every line 2 m above its GT


def test_load_gt_dims(av2_cache: Path) -> None:
    gt2, gt3 = load_gt(av2_cache), load_gt(av2_cache, dims=3)
    stored = cache_gt(av2_cache)
    for sid, (_, lines) in stored.items():
        assert [line.shape[1] for line in gt2[sid][1]] == [2] * len(lines)
        for mine, full in zip(gt3[sid][1], lines, strict=True):
            np.testing.assert_array_equal(mine, full)


# Hypothesis scenes: grid points (exact ties, CDs exactly on thresholds), noisy copies with
# z offsets, reversed copies and random lines.
grid = st.integers(-12, 12).map(lambda v: v * 0.5)
heights = st.integers(-4, 4).map(lambda v: v * 0.25)
jitter = st.floats(-1.0, 1.0, allow_nan=False, width=64)


@st.composite
def line_3d(draw: st.DrawFn) -> np.ndarray:
    """2 to 5 grid vertices; no two consecutive ones share x and y (a vertical step: there
    the point at its arc length may sit on either side within rounding, in either path)."""
    points = [(draw(grid), draw(grid), draw(heights))]
    for _ in range(draw(st.integers(1, 4))):
        x, y = draw(grid), draw(grid)
        if (x, y) != points[-1][:2]:
            points.append((x, y, draw(heights)))
    if len(points) == 1:
        points.append((points[0][0] + 1.0, points[0][1], points[0][2]))
    return np.array(points)


@st.composite
def pred_of(draw: st.DrawFn, gt_lines: list[np.ndarray]) -> np.ndarray:
    kind = draw(st.sampled_from(["copy", "offset", "noisy", "random"]))
    if kind == "random" or not gt_lines:
        return draw(line_3d())
    base = draw(st.sampled_from(gt_lines))
    if kind == "copy":
        return base[::-1].copy() if draw(st.booleans()) else base.copy()
    if kind == "offset":
        return base + np.array([draw(grid), draw(grid), draw(heights)]) * 0.5
    noise = np.array([[draw(jitter), draw(jitter), draw(jitter)] for _ in range(len(base))])
    return base + noise * (0.3, 0.3, 1.0)


@st.composite
def scenes_3d(draw: st.DrawFn) -> tuple[dict, dict]:
    gt, pred = {}, {}
    for frame in range(draw(st.integers(1, 3))):
        sample_id = f"log-{frame}/{draw(st.integers(0, 99))}"
        lines = draw(st.lists(line_3d(), max_size=4))
        classes = np.array(
            draw(st.lists(st.integers(0, 2), min_size=len(lines), max_size=len(lines)))
        )
        gt[sample_id] = (classes.astype(np.int64), lines)
        predicted = draw(st.lists(pred_of(lines), max_size=6))
        count = len(predicted)
        pred_classes = draw(st.lists(st.integers(0, 2), min_size=count, max_size=count))
        scores = draw(st.lists(st.sampled_from([0.2, 0.5, 0.9]), min_size=count, max_size=count))
        pred[sample_id] = (np.array(pred_classes, np.int64), np.array(scores), predicted)
    return gt, pred


@pytest.mark.slow
@settings(max_examples=80, deadline=None, derandomize=True)
@given(scenes_3d())
def test_fast_3d_path_equals_reference(scene: tuple[dict, dict]) -> None:
    gt, pred = scene
    fast = evaluate(gt, pred, dims=3)
    reference = reference_evaluate(gt, pred, code_size=3)
    for name, per_threshold in reference["ap"].items():
        for key, value in per_threshold.items():
            assert abs(fast.ap[name][float(key)] - value) <= 1e-9, (name, key)
    assert fast.dims == 3


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(line_3d(), min_size=1, max_size=6))
def test_3d_resampling_equals_shapely(lines: list[np.ndarray]) -> None:
    counts = np.array([len(line) for line in lines])
    x, y, z = resample_flat_coordinates(np.concatenate(lines), counts, 100, 3)
    for index, line in enumerate(lines):
        expected = reference_resample_3d(line)
        got = np.stack([x[index], y[index], z[index]], axis=1)
        np.testing.assert_allclose(got, expected, atol=1e-9, rtol=0)


def test_evaluate_refuses_2d_polylines_for_3d_scoring() -> None:
    gt = {"s": (np.array([0]), [np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]]])}
    pred = {"s": (np.array([0]), np.array([1.0]), [np.array([[0.0, 0.0], [1.0, 0.0]])])}
    with pytest.raises(InputError, match=r"want \[K, 3\]"):
        evaluate(gt, pred, dims=3)
    assert evaluate(gt, pred).ap["divider"] == {0.2: 1.0, 0.5: 1.0, 1.0: 1.0, 1.5: 1.0}
