"""Which predictions an evaluation scores: those of the selected GT frames.

A predictions file may hold every frame of the split while the protocol evaluates every k-th
(`--interval`): predictions for cache frames outside the selection are ignored (counted, one
note), GT frames without a prediction row count as missed (counted, one warning), and
predictions for frames the cache does not hold at all stay an error (`evaluate`).

Classes: by default every class of the GT cache is scored, and a prediction of a class the
cache lacks is an error (`check_classes`); `evaluate_map --classes` restricts the scored
classes, and then predictions of every other class are dropped and counted
(`restrict_classes`), so that a four-class model is comparable on the three classes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mapdata.errors import InputError
from mapdata.eval.evaluator import PredFrame, describe_class
from mapdata.eval.gt import GTSelection
from mapdata.types import ALL_CLASS_NAMES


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


def check_classes(
    pred: Mapping[str, PredFrame], classes: Sequence[str], gt_source: str, pred_source: str
) -> None:
    """InputError naming the first prediction (sample, index, class) of a class not in
    `classes` (the GT cache's), with the `--classes` way out."""
    allowed = [ALL_CLASS_NAMES.index(name) for name in classes]
    for sample_id, (class_id, _, _) in pred.items():
        bad = np.flatnonzero(~np.isin(np.asarray(class_id), allowed))
        if len(bad):
            index = int(bad[0])
            raise InputError(
                pred_source,
                sample_id,
                f"prediction {index}: {describe_class(int(class_id[index]))} is not a class of "
                f"the GT cache {gt_source} ({', '.join(classes)}); --classes "
                f"{','.join(classes)} scores those and ignores the other predictions",
            )


@dataclass(frozen=True)
class RestrictedPredictions:
    """Predictions of the scored classes only, and how many of each other class were dropped
    (by class name, in id order)."""

    predictions: dict[str, PredFrame]
    dropped: dict[str, int]


def restrict_classes(
    pred: Mapping[str, PredFrame], classes: Sequence[str]
) -> RestrictedPredictions:
    """Keep the predictions of `classes` (names), in their order within each frame."""
    keep_ids = [ALL_CLASS_NAMES.index(name) for name in classes]
    kept: dict[str, PredFrame] = {}
    dropped: list[np.ndarray] = [np.zeros(0, np.int64)]
    for sample_id, (class_id, score, polylines) in pred.items():
        class_id = np.asarray(class_id)
        keep = np.isin(class_id, keep_ids)
        if keep.all():
            kept[sample_id] = (class_id, score, polylines)
            continue
        dropped.append(class_id[~keep].astype(np.int64))
        rows = np.flatnonzero(keep)
        kept[sample_id] = (
            class_id[rows],
            np.asarray(score)[rows],
            [polylines[i] for i in rows.tolist()],
        )
    ids, counts = np.unique(np.concatenate(dropped), return_counts=True)
    named = {_class_name(i): n for i, n in zip(ids.tolist(), counts.tolist(), strict=True)}
    return RestrictedPredictions(kept, named)


def _class_name(class_id: int) -> str:
    if 0 <= class_id < len(ALL_CLASS_NAMES):
        return ALL_CLASS_NAMES[class_id]
    return f"class id {class_id}"
