"""Hand-built cases of known AP for `mapdata.eval.evaluate` (and the reference beside it)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mapdata.errors import InputError
from mapdata.eval import evaluate
from mapdata.eval.ap import average_precision
from tests.reference.eval import reference_evaluate

DIVIDER, PED, BOUNDARY = 0, 1, 2
KEYS = ("0.2", "0.5", "1.0", "1.5")


def line(y: float, x0: float = -10.0, x1: float = 10.0) -> np.ndarray:
    """A straight line along x at lateral offset y."""
    return np.array([[x0, y], [0.5 * (x0 + x1), y], [x1, y]])


def scene() -> dict:
    """Two frames; each class has two lines 5 m apart, so nothing is near another GT."""
    frames = {}
    for index, base in enumerate((0.0, 1.0)):
        lines = [line(base + 5.0 * k) for k in range(6)]
        frames[f"s{index}"] = (np.array([0, 0, 1, 1, 2, 2]), lines)
    return frames


def as_predictions(gt: dict, shift: float = 0.0, score: float = 0.9) -> dict:
    return {
        sid: (classes, np.full(len(classes), score), [p + np.array([0.0, shift]) for p in lines])
        for sid, (classes, lines) in gt.items()
    }


def both(gt: dict, pred: dict) -> tuple[dict, dict]:
    """The fast result as a JSON dict and the reference's, after checking they agree."""
    fast = evaluate(gt, pred).to_json_dict()
    reference = reference_evaluate(gt, pred)
    for name, per_threshold in reference["ap"].items():
        for key, value in per_threshold.items():
            assert fast["ap"][name][key] == pytest.approx(value, abs=1e-12)
    return fast, reference


def test_perfect_predictions_give_one() -> None:
    gt = scene()
    fast, _ = both(gt, as_predictions(gt))
    assert all(v == 1.0 for per in fast["ap"].values() for v in per.values())
    assert fast["mAP_1"] == 1.0
    assert fast["mAP_2"] == 1.0
    assert fast["num_samples"] == 2


def test_shift_of_0_7_m_is_a_true_positive_at_1_0_and_1_5_only() -> None:
    gt = scene()
    fast, _ = both(gt, as_predictions(gt, shift=0.7))
    for per in fast["ap"].values():
        assert [per[k] for k in KEYS] == [0.0, 0.0, 1.0, 1.0]
    assert fast["mAP_1"] == pytest.approx(1 / 3)
    assert fast["mAP_2"] == pytest.approx(2 / 3)


def test_duplicate_prediction_is_a_false_positive() -> None:
    # Two GT dividers; predictions: A (0.9), a duplicate of A (0.8), B (0.7).
    # Ranking TP, FP, TP: recall 1/2, 1/2, 1; precision 1, 1/2, 2/3 -> AP = 1/2 + 1/2 * 2/3.
    gt = {"s": (np.array([0, 0]), [line(0.0), line(5.0)])}
    pred = {
        "s": (np.array([0, 0, 0]), np.array([0.9, 0.8, 0.7]), [line(0.0), line(0.0), line(5.0)])
    }
    fast, _ = both(gt, pred)
    assert fast["ap"]["divider"]["0.5"] == pytest.approx(0.5 + 0.5 * 2 / 3)


def test_no_predictions_give_zero_and_missing_frames_count_as_missed() -> None:
    gt = scene()
    fast, _ = both(gt, {})
    assert all(v == 0.0 for per in fast["ap"].values() for v in per.values())
    # Perfect predictions for one of the two frames: recall stops at 1/2.
    fast, _ = both(gt, {"s0": as_predictions(gt)["s0"]})
    assert all(v == 0.5 for per in fast["ap"].values() for v in per.values())


def test_score_order_matters() -> None:
    gt = {"s": (np.array([0]), [line(0.0)])}
    lines = [line(0.0), line(8.0)]  # a match and a false positive far away
    good_first = {"s": (np.array([0, 0]), np.array([0.9, 0.3]), lines)}
    bad_first = {"s": (np.array([0, 0]), np.array([0.3, 0.9]), lines)}
    assert both(gt, good_first)[0]["ap"]["divider"]["0.5"] == 1.0
    assert both(gt, bad_first)[0]["ap"]["divider"]["0.5"] == 0.5


def test_higher_score_takes_the_gt_even_when_farther() -> None:
    # pred 1: CD 0.4, score 0.9; pred 2: CD 0.1, score 0.5, same GT.
    gt = {"s": (np.array([0]), [line(0.0)])}
    pred = {"s": (np.array([0, 0]), np.array([0.9, 0.5]), [line(0.4), line(0.1)])}
    fast, _ = both(gt, pred)
    assert fast["ap"]["divider"]["0.5"] == 1.0  # pred 1 takes the GT, pred 2 is an FP after it
    # At 0.2 pred 1 fails, takes nothing, so pred 2 is a TP, ranked second: AP 1/2.
    assert fast["ap"]["divider"]["0.2"] == 0.5


def test_no_fall_back_to_the_second_nearest_gt() -> None:
    # GT A at y=0, B at y=0.7. pred 1 (0.9) sits on A; pred 2 (0.8) at y=0.3 is nearest to A
    # (CD 0.3, taken) although B is within 0.5 too (CD 0.4): pred 2 is an FP, never B's TP.
    gt = {"s": (np.array([0, 0]), [line(0.0), line(0.7)])}
    pred = {"s": (np.array([0, 0]), np.array([0.9, 0.8]), [line(0.0), line(0.3)])}
    fast, _ = both(gt, pred)
    assert fast["ap"]["divider"]["0.5"] == 0.5  # TP then FP, half the GT found


def test_classes_are_matched_separately() -> None:
    gt = {"s": (np.array([BOUNDARY]), [line(0.0)])}
    pred = {"s": (np.array([DIVIDER]), np.array([0.9]), [line(0.0)])}
    fast, _ = both(gt, pred)
    assert fast["ap"]["boundary"]["1.5"] == 0.0
    assert fast["ap"]["divider"]["1.5"] == 0.0  # no divider GT at all: 0 by convention


def test_frames_are_aligned_by_sample_id_not_position() -> None:
    gt = scene()
    pred = as_predictions(gt)
    reordered_gt = dict(reversed(list(gt.items())))
    assert evaluate(reordered_gt, pred) == evaluate(gt, pred)
    swapped = {"s0": pred["s1"], "s1": pred["s0"]}  # frames differ by 1 m laterally
    assert evaluate(gt, swapped).ap["divider"][0.5] == 0.0


def test_prediction_for_unknown_sample_is_an_error_naming_it() -> None:
    gt = scene()
    pred = {**as_predictions(gt), "nope": (np.array([0]), np.array([0.5]), [line(0.0)])}
    with pytest.raises(InputError, match="nope") as error:
        evaluate(gt, pred, pred_source="preds.parquet")
    assert "preds.parquet" in str(error.value)


@pytest.mark.parametrize(
    ("pred_frame", "problem"),
    [
        ((np.array([0]), np.array([0.5]), [np.array([[0.0, 0.0]])]), "1 point"),
        ((np.array([0]), np.array([np.nan]), [line(0.0)]), "score is not finite"),
        ((np.array([0]), np.array([0.5]), [np.array([[0.0, 0.0], [np.inf, 1.0]])]), "non-finite"),
        ((np.array([5]), np.array([0.5]), [line(0.0)]), "class id 5"),
        ((np.array([0, 0]), np.array([0.5]), [line(0.0), line(1.0)]), "2 prediction classes"),
        ((np.array([0]), np.array([0.5]), [line(0.0), line(1.0)]), "for 2 polylines"),
    ],
)
def test_bad_predictions_are_errors_naming_sample_and_problem(
    pred_frame: tuple, problem: str
) -> None:
    gt = {"frame-7": (np.array([0]), [line(0.0)])}
    with pytest.raises(InputError, match=problem) as error:
        evaluate(gt, {"frame-7": pred_frame}, pred_source="p.parquet")
    assert "frame-7" in str(error.value)
    assert "p.parquet" in str(error.value)


def test_thresholds_choose_columns_and_json_shape() -> None:
    gt = scene()
    result = evaluate(gt, as_predictions(gt, shift=0.7), thresholds=(0.5, 1.0, 1.5))
    data = json.loads(json.dumps(result.to_json_dict()))
    assert list(data) == ["ap", "mAP_1", "mAP_2", "num_samples", "dims", "protocol"]
    assert data["dims"] == 2
    assert list(data["ap"]) == ["divider", "ped_crossing", "boundary"]
    assert list(data["ap"]["divider"]) == ["0.5", "1.0", "1.5"]
    assert data["mAP_1"] == pytest.approx(1 / 3)  # still over 0.2 / 0.5 / 1.0
    with pytest.raises(ValueError, match="distinct"):
        evaluate(gt, {}, thresholds=(0.5, 0.5))
    with pytest.raises(ValueError, match="> 0"):
        evaluate(gt, {}, thresholds=(0.0,))


def test_average_precision_by_hand() -> None:
    # TP FP TP FP with 3 GT: recall 1/3 (p 1), 2/3 (p 2/3); AP = 1/3 + 1/3 * 2/3.
    ranked = np.array([True, False, True, False])
    assert average_precision(ranked, 3) == pytest.approx(1 / 3 + 2 / 9)
    assert average_precision(np.zeros(0, bool), 2) == 0.0
    assert average_precision(np.array([False, True]), 1) == 0.5
    assert average_precision(np.array([True]), 0) == 0.0


def test_workers_give_identical_results() -> None:
    gt = scene()
    pred = as_predictions(gt, shift=0.3)
    assert evaluate(gt, pred, workers=2) == evaluate(gt, pred, workers=1)


def test_empty_ground_truth_and_predictions_give_zeros() -> None:
    result = evaluate({}, {})
    assert result.num_samples == 0
    assert result.mAP_1 == 0.0
    assert result.mAP_2 == 0.0
    assert all(v == 0.0 for per in result.ap.values() for v in per.values())
