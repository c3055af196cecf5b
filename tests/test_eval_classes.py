"""evaluate_map and `evaluate` on every class of the GT cache: four with centerlines, the
`--classes` restriction, and predictions of a class the cache lacks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.writer import CacheWriter
from mapdata.cli.evaluate_map import main
from mapdata.errors import InputError
from mapdata.eval import evaluate, load_gt, write_predictions
from mapdata.eval.evaluator import PredFrame
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import ALL_CLASS_NAMES, CLASS_NAMES, GTConfig, MapClass

FOUR = GTConfig(classes=ALL_CLASS_NAMES)


def _cache(directory: Path, config: GTConfig) -> Path:
    samples = synthetic_samples(4, config, seed=5, counts=(3, 1, 2), vertices=12)
    with CacheWriter(directory, config, "synthetic", "val", shard_size=2) as writer:
        for sample in samples:
            writer.add(sample)
    return directory


@pytest.fixture(scope="module")
def four_class_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _cache(tmp_path_factory.mktemp("eval4") / "cache", FOUR)


@pytest.fixture(scope="module")
def three_class_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _cache(tmp_path_factory.mktemp("eval3") / "cache", GTConfig())


def _copies(gt_dir: Path, centerline_shift: float = 0.0) -> dict[str, PredFrame]:
    """Every GT line as a prediction (score 0.9); centerlines moved by `centerline_shift` m."""
    predictions: dict[str, PredFrame] = {}
    for sample_id, (classes, lines) in load_gt(gt_dir).items():
        shift = np.where(classes == MapClass.CENTERLINE, centerline_shift, 0.0)
        moved = [line + [0.0, dy] for line, dy in zip(lines, shift.tolist(), strict=True)]
        predictions[sample_id] = (classes, np.full(len(classes), 0.9), moved)
    return predictions


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_four_class_cache_scores_centerline_and_means_over_four(
    four_class_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Perfect dividers, crossings and boundaries, centerlines 500 m off: AP 1, 1, 1, 0, so
    mAP is 3/4 over the cache's four classes and 1 over `--classes` of the three."""
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, _copies(four_class_cache, centerline_shift=500.0))
    out = tmp_path / "four.json"
    code, table, _ = _run(
        ["--gt", str(four_class_cache), "--pred", str(pred), "--json", str(out)], capsys
    )
    assert code == 0 and "centerline" in table
    result = json.loads(out.read_text())
    assert list(result["ap"]) == list(ALL_CLASS_NAMES)
    assert result["ap"]["centerline"]["1.5"] == 0.0
    assert all(result["ap"][name]["0.2"] == pytest.approx(1.0) for name in CLASS_NAMES)
    assert result["mAP_1"] == pytest.approx(0.75) and result["mAP_2"] == pytest.approx(0.75)

    three = tmp_path / "three.json"
    argv = ["--gt", str(four_class_cache), "--pred", str(pred), "--json", str(three)]
    code, _, err = _run([*argv, "--classes", "boundary,divider,ped_crossing"], capsys)
    assert code == 0
    assert "ignored 24 predictions of classes outside --classes (24 centerline)" in err
    restricted = json.loads(three.read_text())
    assert list(restricted["ap"]) == list(CLASS_NAMES)  # id order, whatever the option's
    assert restricted["mAP_1"] == pytest.approx(1.0) and restricted["mAP_2"] == pytest.approx(1.0)


def test_prediction_of_a_class_the_cache_lacks_exits_2_or_is_ignored_under_classes(
    three_class_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A four-class model's predictions against a three-class cache: exit 2 naming the class,
    unless --classes says which to score (then the others are ignored with a note)."""
    copies = _copies(three_class_cache)
    first = next(iter(copies))
    classes, scores, lines = copies[first]
    copies[first] = (
        np.append(classes, MapClass.CENTERLINE),
        np.append(scores, 0.95),
        [*lines, np.array([[0.0, 0.0], [9.0, 1.0]])],
    )
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, copies)
    argv = ["--gt", str(three_class_cache), "--pred", str(pred)]
    code, _, err = _run(argv, capsys)
    assert code == 2
    assert f"{first}" in err and "class id 3 (centerline) is not a class of the GT cache" in err
    assert "--classes divider,ped_crossing,boundary" in err
    out = tmp_path / "out.json"
    code, _, err = _run([*argv, "--classes", ",".join(CLASS_NAMES), "--json", str(out)], capsys)
    assert code == 0 and "ignored 1 predictions of classes outside --classes (1 centerline)" in err
    assert json.loads(out.read_text())["mAP_2"] == pytest.approx(1.0)


def test_classes_the_cache_lacks_or_unknown_names_exit_2(
    three_class_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pred = tmp_path / "pred.parquet"
    write_predictions(pred, _copies(three_class_cache))
    argv = ["--gt", str(three_class_cache), "--pred", str(pred)]
    code, _, err = _run([*argv, "--classes", "divider,centerline"], capsys)
    assert code == 2 and "--classes names centerline, which the GT cache does not have" in err
    for bad in ("divider,lane", "divider,divider"):
        with pytest.raises(SystemExit) as stop:
            main([*argv, "--classes", bad])
        assert stop.value.code == 2
        assert "bad --classes" in capsys.readouterr().err


def test_evaluate_scores_the_given_classes_only(four_class_cache: Path) -> None:
    gt = load_gt(four_class_cache)
    pred = _copies(four_class_cache)
    result = evaluate(gt, pred, (0.5,), classes=ALL_CLASS_NAMES)
    assert list(result.ap) == list(ALL_CLASS_NAMES) and result.mAP_2 == pytest.approx(1.0)
    assert result.num_gt["centerline"] == 24 == result.num_pred["centerline"]
    with pytest.raises(InputError, match=r"class id 3 \(centerline\) is not among the classes"):
        evaluate(gt, pred, (0.5,))  # the default: the three classes
    with pytest.raises(ValueError, match="classes must be distinct names"):
        evaluate(gt, pred, (0.5,), classes=("divider", "lane"))
