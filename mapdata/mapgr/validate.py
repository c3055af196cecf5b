"""Validation: write predictions in the evaluator's Parquet schema, score them with its AP.

GT comes from the cache through the evaluator's own loader (the stored clipped polylines,
metres, GT frame); predictions are matched to it by sample id, never by position.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mapdata.eval import evaluate, write_predictions
from mapdata.eval.evaluator import GTFrame, PredFrame
from mapdata.mapgr.predict import SamplePrediction


def save_predictions(predictions: Sequence[SamplePrediction], path: Path) -> dict[str, PredFrame]:
    """One row per sample (sample_id, pred_class, pred_score, pred_polyline in metres)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    frames: dict[str, PredFrame] = {
        p.sample_id: (p.classes, p.scores, list(p.polylines)) for p in predictions
    }
    write_predictions(path, frames)
    return frames


def evaluate_predictions(
    gt: Mapping[str, GTFrame],
    frames: Mapping[str, PredFrame],
    source: str,
    classes: Sequence[str],
) -> dict[str, Any]:
    """{"ap": per class per threshold, "mAP_1", "mAP_2", "num_samples"} (evaluate_map's JSON)
    over `classes` (the cache's)."""
    return evaluate(gt, frames, classes=classes, pred_source=source).to_json_dict()
