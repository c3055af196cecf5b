"""The literal reference of the Chamfer-AP metric (python loops, shapely).

`reference_evaluate` follows docs/gt_rules.md, "Evaluation", line by line, baseline style: shapely
`interpolate` at 100 arc-length distances, one distance matrix per (prediction, GT) pair,
nearest GT by a strict `<` scan, greedy matching in score order per frame, a pooled ranking
and the VOC area by explicit loops. No pruning, no batching: it is the yardstick the fast path
(`mapdata.eval`) is checked against, in the tests and in scripts/bench_eval.py.

`code_size=3` is the baseline's AV2 3D protocol (hustvl/MapTR maptrv2, `map_utils/mean_ap.py`
`get_cls_results` with code_size 3, `tpfp_chamfer.custom_polyline_score`), transcribed as it
does it: `LineString` of the x, y, z points, `np.linspace(0, line.length, 100)` (shapely's
length is the 2D one), `list(line.interpolate(d).coords)` reshaped to [-1, 3] (GEOS
interpolates z), and scipy's `cdist(..., 'euclidean')` over the 3D points.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy.spatial import distance
from shapely.geometry import LineString

CLASSES = ("divider", "ped_crossing", "boundary")
THRESHOLDS = (0.2, 0.5, 1.0, 1.5)


def reference_resample(polyline: np.ndarray, num_points: int = 100) -> np.ndarray:
    line = shapely.LineString(np.asarray(polyline, np.float64)[:, :2])
    distances = np.linspace(0.0, line.length, num_points)
    return np.array([line.interpolate(d).coords[0] for d in distances])


def reference_resample_3d(polyline: np.ndarray, num_points: int = 100) -> np.ndarray:
    """The baseline's `get_cls_results` resampling with code_size 3."""
    line = LineString(np.asarray(polyline, np.float64)[:, :3])
    distances = np.linspace(0, line.length, num_points)
    return np.array([list(line.interpolate(d).coords) for d in distances]).reshape(-1, 3)


def reference_chamfer_3d(points_a: np.ndarray, points_b: np.ndarray) -> float:
    """The baseline's `custom_polyline_score` Chamfer of one pair (positive, not negated)."""
    dist_mat = distance.cdist(points_a, points_b, "euclidean")
    return (dist_mat.min(-1).mean() + dist_mat.min(-2).mean()) / 2


def reference_chamfer(points_a: np.ndarray, points_b: np.ndarray) -> float:
    squared = ((points_a[:, None, :] - points_b[None, :, :]) ** 2).sum(axis=2)
    distance = np.sqrt(squared)
    return 0.5 * (distance.min(axis=1).mean() + distance.min(axis=0).mean())


def reference_average_precision(ranked_tp: list[bool], num_gt: int) -> float:
    if num_gt == 0:
        return 0.0
    recall, precision, tp = [0.0], [0.0], 0
    for rank, hit in enumerate(ranked_tp, start=1):
        tp += int(hit)
        recall.append(tp / num_gt)
        precision.append(tp / rank)
    recall.append(1.0)
    precision.append(0.0)
    for i in range(len(precision) - 2, -1, -1):
        precision[i] = max(precision[i], precision[i + 1])
    return sum(
        (recall[i + 1] - recall[i]) * precision[i + 1]
        for i in range(len(recall) - 1)
        if recall[i + 1] != recall[i]
    )


def reference_evaluate(
    gt: dict, pred: dict, thresholds: tuple[float, ...] = THRESHOLDS, code_size: int = 2
) -> dict:
    """{"ap": {class: {"0.5": AP}}, "mAP_1", "mAP_2"} by loops; ties as documented.
    `code_size` 3: the distances of the baseline's AV2 3D protocol (module docstring)."""
    resample = reference_resample_3d if code_size == 3 else reference_resample
    chamfer = reference_chamfer_3d if code_size == 3 else reference_chamfer
    ap: dict[str, dict[str, float]] = {}
    for class_id, name in enumerate(CLASSES):
        ap[name] = {}
        # The CD of every pair of a frame is the same for every threshold: compute it once.
        frames = []
        num_gt = 0
        for sample_id in sorted(gt):
            gt_classes, gt_lines = gt[sample_id]
            gts = [resample(g) for c, g in zip(gt_classes, gt_lines, strict=True) if c == class_id]
            num_gt += len(gts)
            preds = []
            if sample_id in pred:
                classes, scores, lines = pred[sample_id]
                for index, (c, s, line) in enumerate(zip(classes, scores, lines, strict=True)):
                    if c == class_id:
                        points = resample(line)
                        cds = [chamfer(points, g) for g in gts]
                        preds.append((float(s), index, cds))
            frames.append((sample_id, len(gts), preds))
        for threshold in thresholds:
            records = []
            for sample_id, count, preds in frames:
                taken = [False] * count
                for score, index, cds in sorted(preds, key=lambda p: (-p[0], p[1])):
                    best, best_cd = -1, math.inf
                    for j, cd in enumerate(cds):
                        if cd < best_cd:
                            best, best_cd = j, cd
                    hit = best >= 0 and best_cd <= threshold and not taken[best]
                    if hit:
                        taken[best] = True
                    records.append((-score, sample_id, index, hit))
            records.sort(key=lambda r: r[:3])
            ap[name][repr(float(threshold))] = reference_average_precision(
                [r[3] for r in records], num_gt
            )

    def mean(keys: tuple[float, ...]) -> float:
        return float(np.mean([np.mean([ap[n][repr(k)] for k in keys]) for n in CLASSES]))

    result = {"ap": ap}
    if all(t in thresholds for t in (0.2, 0.5, 1.0, 1.5)):
        result["mAP_1"] = mean((0.2, 0.5, 1.0))
        result["mAP_2"] = mean((0.5, 1.0, 1.5))
    return result
