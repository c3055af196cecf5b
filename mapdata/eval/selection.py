"""Which predictions an evaluation scores: those of the selected GT frames.

A predictions file may hold every frame of the split while the protocol evaluates every k-th
(`--interval`): predictions for cache frames outside the selection are ignored (counted, one
note), GT frames without a prediction row count as missed (counted, one warning), and
predictions for frames the cache does not hold at all stay an error (`evaluate`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from mapdata.errors import InputError
from mapdata.eval.evaluator import PredFrame
from mapdata.eval.gt import GTSelection


@dataclass(frozen=True)
class AlignedPredictions:
    """The predictions to score, and what was set aside."""

    predictions: dict[str, PredFrame]
    ignored: int  # prediction frames in the cache but outside the selection
    missing: int  # selected GT frames without a prediction row


def align_predictions(
    gt: GTSelection, pred: Mapping[str, PredFrame], gt_source: str, pred_source: str
) -> AlignedPredictions:
    """Drop predictions of unselected cache frames; InputError for an empty selection or an
    empty predictions file (an evaluation of nothing is a mistake, not mAP 0)."""
    if not gt.frames:
        raise InputError(gt_source, None, "the GT cache holds no frames: nothing to evaluate")
    if not pred:
        raise InputError(pred_source, None, "the predictions file has no rows")
    ignored = [sid for sid in pred if sid not in gt.frames and sid in gt.cache_ids]
    kept = {
        sid: frame for sid, frame in pred.items() if sid in gt.frames or sid not in gt.cache_ids
    }
    missing = sum(1 for sid in gt.frames if sid not in kept)
    return AlignedPredictions(kept, len(ignored), missing)
