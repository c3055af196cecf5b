"""A literal numpy transcription of StreamMapNet's vector and raster evaluation.

yuantianyuan01/StreamMapNet at 4c7aaf42116461ad8a8b0f5cdc486903a7f15bb8,
`plugin/datasets/evaluation/vector_eval.py` (`VectorEvaluate.__init__` thresholds by
roi_size, `interp_fixed_num`, `_evaluate_single`, `evaluate`), `AP.py` (`instance_match`,
`average_precision` mode 'area'), `distance.py` (`chamfer_distance_batch`) and
`raster_eval.py` (`RasterEvaluate.evaluate`), step by step in their order, without mmcv,
torch or multiprocessing. One deliberate change: `chamfer_distance_batch` calls
`torch.cdist(p=2)`, which for more than 25 points per set computes distances through a
matrix product (|a|^2 + |b|^2 - 2ab, rounding error around 1e-8 m); here the distance matrix
is scipy's `cdist`, the direct differences the Chamfer distance is defined by. The raster
counts go through float32 as torch's `.sum().float().item()` does (exact below 2^24 pixels).
It is the yardstick of `evaluate_map --protocol streammapnet` and `--raster-iou` in the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import distance
from shapely.geometry import LineString

INTERP_NUM = 200

# StreamMapNet's configs' category ids (nusc_baseline_480_60x30_30e.py, `cat2id`).
CAT2ID = {"ped_crossing": 0, "divider": 1, "boundary": 2}


def thresholds_for(roi_size: tuple[float, float]) -> list[float]:
    """`VectorEvaluate.__init__`: thresholds by roi_size (no others are set: another ROI
    leaves `self.thresholds` undefined and `evaluate` fails)."""
    if roi_size == (60, 30):
        return [0.5, 1.0, 1.5]
    if roi_size == (100, 50):
        return [1.0, 1.5, 2.0]
    raise AttributeError("'VectorEvaluate' object has no attribute 'thresholds'")


def interp_fixed_num(vector: np.ndarray, num_pts: int) -> np.ndarray:
    line = LineString(vector)
    distances = np.linspace(0, line.length, num_pts)
    sampled_points = np.array(
        [list(line.interpolate(distance).coords) for distance in distances]
    ).squeeze()
    return sampled_points


def chamfer_distance_batch(pred_lines: np.ndarray, gt_lines: np.ndarray) -> np.ndarray:
    _, num_pts, coord_dims = pred_lines.shape
    dist_mat = distance.cdist(
        pred_lines.reshape(-1, coord_dims), gt_lines.reshape(-1, coord_dims), "euclidean"
    )
    # (num_query*num_points, num_gt*num_points)
    dist_mat = np.stack(np.split(dist_mat, len(dist_mat) // num_pts))
    # (num_query, num_points, num_gt*num_points)
    dist_mat = np.stack(np.split(dist_mat, dist_mat.shape[-1] // num_pts, axis=-1))
    # (num_gt, num_q, num_pts, num_pts)
    dist1 = dist_mat.min(-1).sum(-1)
    dist2 = dist_mat.min(-2).sum(-1)
    dist_matrix = (dist1 + dist2).transpose(1, 0) / (2 * num_pts)
    return dist_matrix


def average_precision(recalls: np.ndarray, precisions: np.ndarray, mode: str = "area") -> float:
    recalls = recalls[np.newaxis, :]
    precisions = precisions[np.newaxis, :]
    assert recalls.shape == precisions.shape and recalls.ndim == 2
    num_scales = recalls.shape[0]
    ap = 0.0
    assert mode == "area"
    zeros = np.zeros((num_scales, 1), dtype=recalls.dtype)
    ones = np.ones((num_scales, 1), dtype=recalls.dtype)
    mrec = np.hstack((zeros, recalls, ones))
    mpre = np.hstack((zeros, precisions, zeros))
    for i in range(mpre.shape[1] - 1, 0, -1):
        mpre[:, i - 1] = np.maximum(mpre[:, i - 1], mpre[:, i])
    ind = np.where(mrec[0, 1:] != mrec[0, :-1])[0]
    ap = np.sum((mrec[0, ind + 1] - mrec[0, ind]) * mpre[0, ind + 1])
    return ap


def instance_match(
    pred_lines: np.ndarray, scores: np.ndarray, gt_lines: np.ndarray, thresholds: list[float]
) -> list:
    num_preds = pred_lines.shape[0]
    num_gts = gt_lines.shape[0]
    tp_fp_list = []
    tp = np.zeros((num_preds), dtype=np.float32)
    fp = np.zeros((num_preds), dtype=np.float32)
    if num_gts == 0:
        fp[...] = 1
        for _ in thresholds:
            tp_fp_list.append((tp.copy(), fp.copy()))
        return tp_fp_list
    if num_preds == 0:
        for _ in thresholds:
            tp_fp_list.append((tp.copy(), fp.copy()))
        return tp_fp_list
    assert pred_lines.shape[1] == gt_lines.shape[1], "sample points num should be the same"
    matrix = chamfer_distance_batch(pred_lines, gt_lines)
    matrix_min = matrix.min(axis=1)
    matrix_argmin = matrix.argmin(axis=1)
    sort_inds = np.argsort(-scores)
    for thr in thresholds:
        tp = np.zeros((num_preds), dtype=np.float32)
        fp = np.zeros((num_preds), dtype=np.float32)
        gt_covered = np.zeros(num_gts, dtype=bool)
        for i in sort_inds:
            if matrix_min[i] <= thr:
                matched_gt = matrix_argmin[i]
                if not gt_covered[matched_gt]:
                    gt_covered[matched_gt] = True
                    tp[i] = 1
                else:
                    fp[i] = 1
            else:
                fp[i] = 1
        tp_fp_list.append((tp, fp))
    return tp_fp_list


def evaluate_single(
    pred_vectors: list, scores: list, groundtruth: list, thresholds: list[float]
) -> dict:
    pred_lines = []
    for vector in pred_vectors:
        vector = np.array(vector)
        vector_interp = interp_fixed_num(vector, INTERP_NUM)
        pred_lines.append(vector_interp)
    pred_lines = np.stack(pred_lines) if pred_lines else np.zeros((0, INTERP_NUM, 2))
    gt_lines = []
    for vector in groundtruth:
        vector_interp = interp_fixed_num(vector, INTERP_NUM)
        gt_lines.append(vector_interp)
    gt_lines = np.stack(gt_lines) if gt_lines else np.zeros((0, INTERP_NUM, 2))
    scores = np.array(scores)
    tp_fp_list = instance_match(pred_lines, scores, gt_lines, thresholds)
    tp_fp_score_by_thr = {}
    for i, thr in enumerate(thresholds):
        tp, fp = tp_fp_list[i]
        tp_fp_score = np.hstack([tp[:, None], fp[:, None], scores[:, None]])
        tp_fp_score_by_thr[thr] = tp_fp_score
    return tp_fp_score_by_thr


def vector_evaluate(
    gts: dict, results: dict, roi_size: tuple[float, float], cat2id: dict = CAT2ID
) -> dict:
    """`VectorEvaluate.evaluate` on gts {token: {label: [vectors]}} and results {token:
    {'vectors', 'scores', 'labels'}}: {category: {'AP@thr': AP, 'AP': mean}, 'mAP': mean}."""
    thresholds = thresholds_for(roi_size)
    id2cat = {v: k for k, v in cat2id.items()}
    samples_by_cls = {label: [] for label in id2cat}
    num_gts = {label: 0 for label in id2cat}
    for token, gt in gts.items():
        if token in results:  # noqa: SIM108, SIM401 (the reference's own form)
            pred = results[token]
        else:
            pred = {"vectors": [], "scores": [], "labels": []}
        vectors_by_cls = {label: [] for label in id2cat}
        scores_by_cls = {label: [] for label in id2cat}
        for i in range(len(pred["labels"])):
            label = pred["labels"][i]
            vectors_by_cls[label].append(pred["vectors"][i])
            scores_by_cls[label].append(pred["scores"][i])
        for label in id2cat:
            samples_by_cls[label].append((vectors_by_cls[label], scores_by_cls[label], gt[label]))
            num_gts[label] += len(gt[label])
    result_dict: dict = {}
    sum_mAP = 0
    for label in id2cat:
        samples = samples_by_cls[label]
        result_dict[id2cat[label]] = {}
        sum_AP = 0
        tpfp_score_list = [evaluate_single(*sample, thresholds=thresholds) for sample in samples]
        for thr in thresholds:
            tp_fp_score = [i[thr] for i in tpfp_score_list]
            tp_fp_score = np.vstack(tp_fp_score)
            sort_inds = np.argsort(-tp_fp_score[:, -1])
            tp = tp_fp_score[sort_inds, 0]
            fp = tp_fp_score[sort_inds, 1]
            tp = np.cumsum(tp, axis=0)
            fp = np.cumsum(fp, axis=0)
            eps = np.finfo(np.float32).eps
            recalls = tp / np.maximum(num_gts[label], eps)
            precisions = tp / np.maximum((tp + fp), eps)
            AP = average_precision(recalls, precisions, "area")
            sum_AP += AP
            result_dict[id2cat[label]].update({f"AP@{thr}": AP})
        AP = sum_AP / len(thresholds)
        sum_mAP += AP
        result_dict[id2cat[label]].update({"AP": AP})
    mAP = sum_mAP / len(id2cat.keys())
    result_dict.update({"mAP": mAP})
    return result_dict


def raster_evaluate(gts: dict, results: dict, cat2id: dict, canvas_shape: tuple) -> dict:
    """`RasterEvaluate.evaluate` on gts {token: bool [C, H, W]} and results {token:
    {'semantic_mask': bool [C, H, W]}}: {category: IoU, 'mIoU': mean}. A token without a
    result gets an empty mask of `canvas_shape` (the reference names `self.canvas_size`,
    which it never sets)."""
    id2cat = {v: k for k, v in cat2id.items()}
    result_dict: dict = {}
    gts_list = []
    preds = []
    for token, gt in gts.items():
        gts_list.append(gt)
        if token in results:  # noqa: SIM108 (the reference's own form)
            pred = results[token]["semantic_mask"]
        else:
            pred = np.zeros(canvas_shape, bool)
        preds.append(pred)
    preds_array = np.stack(preds).astype(bool)
    gts_array = np.stack(gts_list).astype(bool)
    total = 0
    for i in range(gts_array.shape[1]):
        category = id2cat[i]
        pred = preds_array[:, i]
        gt = gts_array[:, i]
        # torch's `.sum().float().item()`: the count through float32.
        intersect = float(np.float32((pred & gt).sum()))
        union = float(np.float32((pred | gt).sum()))
        result_dict[category] = intersect / (union + 1e-7)
        total += result_dict[category]
    result_dict["mIoU"] = total / gts_array.shape[1]
    return result_dict


def inputs_from_frames(gt: dict, pred: dict) -> tuple[dict, dict]:
    """mapdata's in-memory GT {sample_id: (classes, polylines)} and predictions {sample_id:
    (classes, scores, polylines)} in the reference's shapes (gts, results), with StreamMapNet's
    label ids; x, y only."""
    label_of = {("divider", "ped_crossing", "boundary").index(n): i for n, i in CAT2ID.items()}
    gts = {}
    for token, (classes, lines) in gt.items():
        gts[token] = {label: [] for label in CAT2ID.values()}
        for class_id, line in zip(np.asarray(classes).tolist(), lines, strict=True):
            gts[token][label_of[class_id]].append(np.asarray(line, np.float64)[:, :2])
    results = {
        token: {
            "vectors": [np.asarray(line, np.float64)[:, :2] for line in lines],
            "scores": [float(s) for s in scores],
            "labels": [label_of[int(c)] for c in classes],
        }
        for token, (classes, scores, lines) in pred.items()
    }
    return gts, results


def reference_evaluate_streammapnet(gt: dict, pred: dict, roi_size: tuple[float, float]) -> dict:
    """`vector_evaluate` of mapdata-shaped inputs, as {"ap": {class: {"0.5": AP}}, "mAP"}."""
    result = vector_evaluate(*inputs_from_frames(gt, pred), roi_size)
    return {
        "ap": {
            name: {repr(float(t)): result[name][f"AP@{t}"] for t in thresholds_for(roi_size)}
            for name in CAT2ID
        },
        "mAP": result["mAP"],
    }
