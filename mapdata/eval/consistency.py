"""Consistency-aware AP (MapTracker's C-mAP): a match must keep its predicted track.

Rule (woodfrog/maptracker, `tools/tracking/calculate_cmap.py`): per threshold, the frames of
each scene are walked in time order and, within a frame, the predictions of a class in their
order in the predictions file. The first true positive matched to a GT element (its track id,
per class) makes its predicted track the element's owner for the rest of the scene; a later
true positive matched to that element under another predicted track id becomes a false
positive. Everything else is the plain evaluation's: the same matches, the pooled ranking and
VOC-area AP, so C-AP <= AP and they are equal for predictions whose tracks never switch.
The thresholds are MapTracker's, set by the ROI's x extent: 0.5 / 1.0 / 1.5 m for 60 m,
1.0 / 1.5 / 2.0 m for 100 m.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mapdata.errors import InputError
from mapdata.types import ALL_CLASS_NAMES

# (classes, scores, polylines) of a predicted frame: `mapdata.eval.evaluator.PredFrame`, which
# imports this module.
PredFrame = tuple[np.ndarray, np.ndarray, Sequence[np.ndarray]]

# x extent of the ROI (metres) -> C-mAP thresholds (metres), as calculate_cmap.py sets them.
CMAP_THRESHOLDS: dict[float, tuple[float, ...]] = {
    60.0: (0.5, 1.0, 1.5),
    100.0: (1.0, 1.5, 2.0),
}


def cmap_thresholds(roi: tuple[float, float, float, float]) -> tuple[float, ...]:
    """MapTracker's C-mAP thresholds for a GT cache's ROI; ValueError for another size."""
    extent = roi[2] - roi[0]
    for size, thresholds in CMAP_THRESHOLDS.items():
        if math.isclose(extent, size, abs_tol=1e-6):
            return thresholds
    raise ValueError(
        f"C-mAP defines thresholds for ROIs 60 m or 100 m long (x); this cache's is {extent:g} m"
    )


@dataclass(frozen=True)
class Tracks:
    """What the consistency rule needs: per GT frame its instances' track ids (int64 [N],
    aligned with the GT polylines) and its (scene_id, timestamp_ns); per predicted frame its
    predictions' track ids (aligned with the predictions); the C-mAP thresholds."""

    gt: Mapping[str, np.ndarray]
    pred: Mapping[str, np.ndarray]
    scene: Mapping[str, tuple[str, int]]
    thresholds: tuple[float, ...]


def consistent_true_positives(
    true_positive: np.ndarray,
    thresholds: Sequence[float],
    tracks: Tracks,
    sample_ids: Sequence[str],
    frame: np.ndarray,
    rank: np.ndarray,
    class_id: np.ndarray,
    gt_rank: np.ndarray,
) -> np.ndarray:
    """The TP flags [M, len(thresholds)] with the consistency rule applied, for predictions
    given by frame (index into `sample_ids`), position in the frame, class and the frame-local
    index of the GT they matched (their nearest GT). ValueError naming the sample when its
    track ids do not cover its predictions or its matched GT."""
    adjusted = true_positive.copy()
    if not len(frame):
        return adjusted
    scene_code, stamp = _scene_order(tracks, sample_ids)
    frames, counts = np.unique(frame, return_counts=True)
    pred_ids = [_ids(tracks.pred, sample_ids[f]) for f in frames.tolist()]
    for f, count, ids in zip(frames.tolist(), counts.tolist(), pred_ids, strict=True):
        if len(ids) != count:
            raise ValueError(
                f"sample {sample_ids[f]}: {len(ids)} track ids for {count} predictions"
            )
    pred_id = np.concatenate(pred_ids)
    gt_id = np.full(len(frame), -1, np.int64)
    matched = np.flatnonzero(gt_rank >= 0)
    for f in np.unique(frame[matched]).tolist():
        rows = matched[frame[matched] == f]
        ids = _ids(tracks.gt, sample_ids[f])
        if int(gt_rank[rows].max()) >= len(ids):
            raise ValueError(f"sample {sample_ids[f]}: {len(ids)} GT track ids, too few")
        gt_id[rows] = ids[gt_rank[rows]]
    # Predictions arrive frame by frame in `sample_ids` order, each frame's in file order.
    order = np.lexsort((rank, frame, stamp[frame], scene_code[frame]))
    wanted = set(tracks.thresholds)
    for column, threshold in enumerate(thresholds):
        if threshold not in wanted:
            continue
        owner: dict[tuple[int, int, int], int] = {}
        for row in order[true_positive[order, column]].tolist():
            key = (int(scene_code[frame[row]]), int(class_id[row]), int(gt_id[row]))
            if owner.setdefault(key, int(pred_id[row])) != pred_id[row]:
                adjusted[row, column] = False
    return adjusted


def _scene_order(tracks: Tracks, sample_ids: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: a code of its scene and its timestamp."""
    scenes = [tracks.scene[sid][0] for sid in sample_ids]
    _, codes = np.unique(np.asarray(scenes, dtype=object), return_inverse=True)
    stamps = np.array([tracks.scene[sid][1] for sid in sample_ids], np.int64)
    return codes.astype(np.int64), stamps


def _ids(table: Mapping[str, np.ndarray], sample_id: str) -> np.ndarray:
    return np.asarray(table.get(sample_id, np.zeros(0, np.int64)), np.int64)


def check_tracks(
    gt_ids: Mapping[str, np.ndarray],
    gt_counts: Mapping[str, int],
    pred_ids: Mapping[str, np.ndarray],
    predictions: Mapping[str, PredFrame],
    gt_source: str,
    pred_source: str,
) -> None:
    """InputError naming the frame whose track ids do not align with its instances."""
    for sample_id, count in gt_counts.items():
        if len(gt_ids[sample_id]) != count:
            raise InputError(
                gt_source, sample_id, f"{len(gt_ids[sample_id])} track ids for {count} instances"
            )
    for sample_id, (classes, _, _) in predictions.items():
        ids = pred_ids.get(sample_id)
        if ids is None or len(ids) != len(classes):
            found = "no" if ids is None else str(len(ids))
            raise InputError(
                pred_source, sample_id, f"{found} track ids for {len(classes)} predictions"
            )


def scored_tracks(
    gt_ids: Mapping[str, np.ndarray],
    scene: Mapping[str, tuple[str, int]],
    gt_frames: Mapping[str, tuple[np.ndarray, Sequence[np.ndarray]]],
    pred_ids: Mapping[str, np.ndarray],
    predictions: Mapping[str, PredFrame],
    classes: Sequence[str],
    thresholds: tuple[float, ...],
    sources: tuple[str, str],
) -> Tracks:
    """The `Tracks` of an evaluation: the ids of `predictions` (all classes, as aligned with
    the file) kept for the scored `classes`, each frame's ids checked against its GT and
    predictions (InputError naming the file and the sample)."""
    gt_counts = {sid: len(lines) for sid, (_, lines) in gt_frames.items()}
    check_tracks(gt_ids, gt_counts, pred_ids, predictions, *sources)
    kept = restrict_track_ids(pred_ids, predictions, classes)
    return Tracks({sid: gt_ids[sid] for sid in gt_frames}, kept, scene, thresholds)


def restrict_track_ids(
    pred_ids: Mapping[str, np.ndarray],
    predictions: Mapping[str, PredFrame],
    classes: Sequence[str],
) -> dict[str, np.ndarray]:
    """The track ids of the predictions of `classes` only (as `restrict_classes` keeps them)."""
    keep = [ALL_CLASS_NAMES.index(name) for name in classes]
    return {
        sid: np.asarray(pred_ids[sid])[np.isin(np.asarray(predictions[sid][0]), keep)]
        for sid in predictions
        if sid in pred_ids
    }
