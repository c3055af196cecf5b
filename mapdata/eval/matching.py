"""Per-frame greedy matching of predictions to GT for a batch of frames (the fast path).

For every prediction: its nearest GT by Chamfer distance among the GT of the same frame and
class, then, per threshold tau, a true positive if that CD <= tau and no higher-scored
prediction of the frame took the same GT (no fall-back; docs/gt_rules.md, "Evaluation").

Pairs are pruned before any distance is computed, by two lower bounds of the CD (gap of the
line boxes, then the chunk-box bound of `chamfer`; both 2D, which bound a 3D CD as well): a
pruned pair has CD > max tau, so it can never be a match, and whenever it would have been the
nearest GT the prediction is a false positive either way. CDs come from `chamfer_fast`;
whenever a decision (which GT is nearest, which side of a threshold) lies within its error
bound, the pairs involved are recomputed with `chamfer_exact`, so results equal those of the
literal definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapdata.eval import chamfer

# Pruning compares lower bounds with max tau plus this margin, far above rounding error.
_PRUNE_MARGIN = 1e-9


@dataclass(frozen=True)
class LineSet:
    """Resampled lines of a batch of frames: frame index [N], class id [N], x and y [N, M],
    and z [N, M] when the distance is 3D (None: 2D)."""

    frame: np.ndarray
    class_id: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray | None = None


def candidate_pairs(pred: LineSet, gt: LineSet) -> tuple[np.ndarray, np.ndarray]:
    """All (pred, gt) index pairs of the same frame and class, by pred then by gt index."""
    num_classes = int(max(pred.class_id.max(initial=0), gt.class_id.max(initial=0))) + 1
    pred_group = pred.frame.astype(np.int64) * num_classes + pred.class_id
    gt_group = gt.frame.astype(np.int64) * num_classes + gt.class_id
    gt_order = np.argsort(gt_group, kind="stable")
    sorted_group = gt_group[gt_order]
    low = np.searchsorted(sorted_group, pred_group, side="left")
    count = np.searchsorted(sorted_group, pred_group, side="right") - low
    pred_index = np.repeat(np.arange(len(pred_group)), count)
    first_of_pred = np.repeat(np.cumsum(count) - count, count)
    within = np.arange(len(pred_index)) - first_of_pred
    gt_index = gt_order[np.repeat(low, count) + within]
    return pred_index, gt_index


def prune_pairs(
    pred_chunks: np.ndarray,
    gt_chunks: np.ndarray,
    pred_index: np.ndarray,
    gt_index: np.ndarray,
    max_threshold: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Keep the pairs whose CD lower bounds are <= max_threshold (plus a rounding margin).

    From cheap to tight: the gap between whole-line boxes, the bound with half as many
    chunks, then the bound with all chunks.
    """
    limit = max_threshold + _PRUNE_MARGIN
    gap = chamfer.box_gap(
        chamfer.line_boxes(pred_chunks)[pred_index], chamfer.line_boxes(gt_chunks)[gt_index]
    )
    keep = gap <= limit
    pred_index, gt_index = pred_index[keep], gt_index[keep]
    for pred_level, gt_level in (
        (chamfer.merge_chunks(pred_chunks), chamfer.merge_chunks(gt_chunks)),
        (pred_chunks, gt_chunks),
    ):
        bound = chamfer.chunk_box_bound(pred_level[pred_index], gt_level[gt_index])
        keep = bound <= limit
        pred_index, gt_index = pred_index[keep], gt_index[keep]
    return pred_index, gt_index


def nearest_gt(pred: LineSet, gt: LineSet, thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per prediction: index of its nearest GT (-1 if none can be within max tau) and that CD.

    The CD returned for a prediction is exact or on the same side of every threshold as the
    exact one; ties between GT at equal CD go to the lowest GT index.
    """
    num_pred = len(pred.frame)
    best = np.full(num_pred, -1, np.int64)
    best_cd = np.full(num_pred, np.inf)
    max_threshold = float(thresholds.max())
    pred_index, gt_index = candidate_pairs(pred, gt)
    pred_chunks = chamfer.chunk_boxes(pred.x, pred.y)
    gt_chunks = chamfer.chunk_boxes(gt.x, gt.y)
    pred_index, gt_index = prune_pairs(pred_chunks, gt_chunks, pred_index, gt_index, max_threshold)
    if len(pred_index) == 0:
        return best, best_cd

    value, bound = chamfer.chamfer_fast(
        pred.x, pred.y, gt.x, gt.y, pred_index, gt_index, pred.z, gt.z
    )

    # Per prediction: smallest value and largest error bound over its pairs.
    starts = np.flatnonzero(np.r_[True, pred_index[1:] != pred_index[:-1]])
    owners = pred_index[starts]
    low = np.minimum.reduceat(value, starts)
    slack = np.maximum.reduceat(bound, starts)
    pair_owner = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(pred_index)]))
    contender = value - bound <= low[pair_owner] + slack[pair_owner]
    num_contenders = np.add.reduceat(contender.astype(np.int64), starts)
    near_threshold = (np.abs(low[:, None] - thresholds[None, :]) <= slack[:, None]).any(axis=1)
    reachable = low - slack <= max_threshold
    unsettled = reachable & ((num_contenders > 1) | near_threshold)

    recompute = contender & unsettled[pair_owner]
    if recompute.any():
        value = value.copy()
        pi, gi = pred_index[recompute], gt_index[recompute]
        pz = None if pred.z is None else pred.z[pi]
        gz = None if gt.z is None else gt.z[gi]
        value[recompute] = chamfer.chamfer_exact(pred.x[pi], pred.y[pi], gt.x[gi], gt.y[gi], pz, gz)
        # A non-contender can never be nearest; keep it out of the exact argmin.
        value[~contender & unsettled[pair_owner]] = np.inf

    # First pair of the smallest value per prediction (pairs are in gt index order).
    order = np.lexsort((np.arange(len(value)), value, pair_owner))
    first = np.flatnonzero(np.r_[True, pair_owner[order][1:] != pair_owner[order][:-1]])
    chosen = order[first]
    best[owners] = gt_index[chosen]
    best_cd[owners] = value[chosen]
    return best, best_cd


def greedy_true_positives(
    frame: np.ndarray,
    score: np.ndarray,
    best: np.ndarray,
    best_cd: np.ndarray,
    thresholds: np.ndarray,
) -> np.ndarray:
    """TP flags [num_pred, num_thresholds] of the per-frame greedy matching.

    Within a frame, predictions are taken by descending score (ties by position); a prediction
    is a TP at tau if its nearest GT is within tau and not taken by an earlier prediction.
    `best` holds GT indices unique across frames, so frames need no separate loop.
    """
    order = np.lexsort((np.arange(len(frame)), -score.astype(np.float64), frame))
    true_positive = np.zeros((len(frame), len(thresholds)), bool)
    for column, threshold in enumerate(thresholds):
        passing = order[(best[order] >= 0) & (best_cd[order] <= threshold)]
        _, first = np.unique(best[passing], return_index=True)
        true_positive[passing[first], column] = True
    return true_positive
