"""A literal numpy transcription of MapTracker's consistency-aware mAP (C-mAP).

woodfrog/maptracker, `tools/tracking/calculate_cmap.py` (`instance_match`, `_evaluate_single`,
`match_gt_w_pred`, `get_scene_matching_result`, `pred2gt_global_matching`,
`get_tpfp_from_scene_single`, `get_mAP`, the thresholds of `main`) with
`cmap_utils/match_utils.py` (`find_matchings_chamfer`), `cmap_utils/utils.py`
(`interp_fixed_num`, `chamfer_distance_batch`, `average_precision` mode 'area') and
`cmap_utils/data_utils.py` (`get_gts`' 20-point GT, `prepare_data_multi`'s 200-point
interpolation and counts), step by step in their order, without mmcv, torch or
multiprocessing. `chamfer_distance_batch`'s `torch.cdist` is scipy's `cdist` here (direct
differences). Inputs are MapTracker's own structures: GT vectors per token and label, the
prediction records (labels, scores, vectors, global_ids, scene_name, local_idx), the GT
tracks' `instance_ids` per scene, and the scene -> tokens lists. The yardstick of
`evaluate(..., consistency=...)` in the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import distance
from shapely.geometry import LineString

CAT2ID = {"ped_crossing": 0, "divider": 1, "boundary": 2}
INTERP_NUM = 200


def thresholds_for(roi_size: tuple[float, float]) -> list[float]:
    """`main`: the thresholds by roi_size[0]."""
    if roi_size[0] == 60:
        return [0.5, 1.0, 1.5]
    if roi_size[0] == 100:
        return [1.0, 1.5, 2.0]
    raise ValueError(f"roi size {roi_size} not supported, check again...")


def interp_fixed_num(vector: np.ndarray, num_pts: int) -> np.ndarray:
    line = LineString(vector)
    distances = np.linspace(0, line.length, num_pts)
    return np.array([list(line.interpolate(d).coords) for d in distances]).squeeze()


def chamfer_distance_batch(pred_lines: np.ndarray, gt_lines: np.ndarray) -> np.ndarray:
    _, num_pts, coord_dims = pred_lines.shape
    dist_mat = distance.cdist(pred_lines.reshape(-1, coord_dims), gt_lines.reshape(-1, coord_dims))
    # (num_query * num_pts, num_gt * num_pts) -> (num_gt, num_query, num_pts, num_pts)
    dist_mat = np.stack(np.split(dist_mat, len(pred_lines)))
    dist_mat = np.stack(np.split(dist_mat, len(gt_lines), axis=-1))
    dist1 = dist_mat.min(-1).sum(-1)
    dist2 = dist_mat.min(-2).sum(-1)
    return (dist1 + dist2).transpose(1, 0) / (2 * num_pts)


def average_precision(recalls: np.ndarray, precisions: np.ndarray) -> float:
    recalls = recalls[np.newaxis, :]
    precisions = precisions[np.newaxis, :]
    zeros = np.zeros((1, 1), dtype=recalls.dtype)
    ones = np.ones((1, 1), dtype=recalls.dtype)
    mrec = np.hstack((zeros, recalls, ones))
    mpre = np.hstack((zeros, precisions, zeros))
    for i in range(mpre.shape[1] - 1, 0, -1):
        mpre[:, i - 1] = np.maximum(mpre[:, i - 1], mpre[:, i])
    ind = np.where(mrec[0, 1:] != mrec[0, :-1])[0]
    return float(np.sum((mrec[0, ind + 1] - mrec[0, ind]) * mpre[0, ind + 1]))


def instance_match(pred_lines, scores, gt_lines, threshold):
    num_preds, num_gts = pred_lines.shape[0], gt_lines.shape[0]
    tp = np.zeros(num_preds, dtype=np.float32)
    fp = np.zeros(num_preds, dtype=np.float32)
    if num_gts == 0:
        fp[...] = 1
        return tp.copy(), fp.copy()
    if num_preds == 0:
        return tp.copy(), fp.copy()
    matrix = chamfer_distance_batch(pred_lines, gt_lines)
    matrix_min = matrix.min(axis=1)
    matrix_argmin = matrix.argmin(axis=1)
    sort_inds = np.argsort(-scores)
    gt_covered = np.zeros(num_gts, dtype=bool)
    for i in sort_inds:
        if matrix_min[i] <= threshold:
            matched_gt = matrix_argmin[i]
            if not gt_covered[matched_gt]:
                gt_covered[matched_gt] = True
                tp[i] = 1
            else:
                fp[i] = 1
        else:
            fp[i] = 1
    return tp.copy(), fp.copy()


def _evaluate_single(pred_vectors, scores, gt_vectors, threshold):
    pred_lines = np.array(pred_vectors)
    gt_lines = np.array(gt_vectors)
    if len(pred_lines) == 0 or len(gt_lines) == 0:
        return np.zeros((0, 3))
    scores = np.array(scores)
    tp, fp = instance_match(pred_lines, scores, gt_lines, threshold)
    return np.hstack([tp[:, None], fp[:, None], scores[:, None]])


def find_matchings_chamfer(pred_vectors, gt_vectors, score_dict, thresh):
    matchings = {}
    for label, src_instances in pred_vectors.items():
        tgt_instances = gt_vectors[label]
        num_gts, num_preds = len(tgt_instances), len(src_instances)
        label_matching = [-1 for _ in range(num_preds)]
        label_matching_reverse = [-1 for _ in range(num_gts)]
        if num_preds == 0 or num_gts == 0:
            matchings[label] = (label_matching, label_matching_reverse)
            continue
        cdist = chamfer_distance_batch(np.asarray(src_instances), np.asarray(tgt_instances))
        label_score = np.array(score_dict[label])
        matrix_min = cdist.min(axis=1)
        matrix_argmin = cdist.argmin(axis=1)
        sort_inds = np.argsort(-label_score)
        gt_covered = np.zeros(num_gts, dtype=bool)
        for i in sort_inds:
            if matrix_min[i] <= thresh:
                matched_gt = matrix_argmin[i]
                if not gt_covered[matched_gt]:
                    gt_covered[matched_gt] = True
                    label_matching[i] = matched_gt
                    label_matching_reverse[matched_gt] = i
        matchings[label] = (label_matching, label_matching_reverse)
    return matchings


def match_gt_w_pred(curr_data, curr_data_gt, thresh):
    curr_vectors = {label: [] for label in CAT2ID.values()}
    curr_scores = {label: [] for label in CAT2ID.values()}
    for i in range(len(curr_data["labels"])):
        curr_vectors[curr_data["labels"][i]].append(curr_data["vectors"][i])
        curr_scores[curr_data["labels"][i]].append(curr_data["scores"][i])
    stacked = {k: np.stack(v, 0) if len(v) else v for k, v in curr_vectors.items()}
    gt = {k: np.stack(list(v), 0) if len(v) else v for k, v in curr_data_gt.items()}
    return find_matchings_chamfer(stacked, gt, curr_scores, thresh=thresh)


def get_scene_matching_result(gts, pred_results, scene_name2token, scene_name, thresh):
    pred_matching_seq, pred2gt_matchings_seq = [], []
    choose_scene = pred_results[scene_name2token[scene_name][0]]["scene_name"]
    for local_idx, token in enumerate(scene_name2token[scene_name]):
        prev_data = pred_results[token]
        assert prev_data["scene_name"] == choose_scene
        assert prev_data["local_idx"] == local_idx
        pred_matching = {label: [] for label in CAT2ID.values()}
        for i in range(len(prev_data["labels"])):
            pred_matching[prev_data["labels"][i]].append(prev_data["global_ids"][i])
        pred_matching_seq.append(pred_matching)
        pred2gt_matchings_seq.append(match_gt_w_pred(prev_data, gts[token], thresh))
    return pred_matching_seq, pred2gt_matchings_seq


def pred2gt_global_matching(ids_info, ids_info_gt, pred2gt_seq):
    pred2gt_global_seq = []
    for frame_idx in range(len(pred2gt_seq)):
        f_match = pred2gt_seq[frame_idx]
        f_ids_info, f_ids_info_gt = ids_info[frame_idx], ids_info_gt[frame_idx]
        pred2gt_match_dict = {}
        for label in f_ids_info:
            pred2gt_match_dict[label] = {}
            for pred_match_idx, gt_match_idx in enumerate(f_match[label][0]):
                pred_glb = f_ids_info[label][pred_match_idx]
                gt_glb = f_ids_info_gt[label][gt_match_idx] if gt_match_idx != -1 else -1
                pred2gt_match_dict[label][pred_glb] = gt_glb
        pred2gt_global_seq.append(pred2gt_match_dict)
    return pred2gt_global_seq


def get_tpfp_from_scene_single(
    scene_name, consist, scene_name2token, pred_results, gts, gt_matching, threshold
):
    tpfp_score_record = {0: [], 1: [], 2: []}
    scene_gt_matching = gt_matching[scene_name]["instance_ids"]
    if consist:
        scene_pred_matching, pred2gt_seq = get_scene_matching_result(
            gts, pred_results, scene_name2token, scene_name, threshold
        )
        pred2gt_global_seq = pred2gt_global_matching(
            scene_pred_matching, scene_gt_matching, pred2gt_seq
        )
    gt_flag_dict = {label: {} for label in CAT2ID.values()}
    for frame_idx, token in enumerate(scene_name2token[scene_name]):
        prev_data = pred_results[token]
        vectors_gt = gts[token]
        vectors = {label: [] for label in CAT2ID.values()}
        scores = {label: [] for label in CAT2ID.values()}
        for i in range(len(prev_data["labels"])):
            vectors[prev_data["labels"][i]].append(prev_data["vectors"][i])
            scores[prev_data["labels"][i]].append(prev_data["scores"][i])
        for label in CAT2ID.values():
            tpfp_score = _evaluate_single(
                vectors[label], scores[label], vectors_gt[label], threshold
            )
            if consist:
                for vec_idx, _ in enumerate(tpfp_score):
                    curr_pred2gt_match = pred2gt_global_seq[frame_idx][label]
                    match_glb_pred_idx = scene_pred_matching[frame_idx][label][vec_idx]
                    match_glb_gt_idx = curr_pred2gt_match[match_glb_pred_idx]
                    if match_glb_gt_idx not in gt_flag_dict[label]:
                        gt_flag_dict[label][match_glb_gt_idx] = match_glb_pred_idx
                    elif match_glb_pred_idx != gt_flag_dict[label][match_glb_gt_idx]:
                        tpfp_score[vec_idx][:2] = np.array([0, 1])
            tpfp_score_record[label].append(tpfp_score)
    return tpfp_score_record


def get_map(tpfp_score_record, num_gts, threshold):
    result = {}
    for cat_name, label in CAT2ID.items():
        tp_fp_score = np.vstack([np.vstack(i[label]) for i in tpfp_score_record])
        sort_inds = np.argsort(-tp_fp_score[:, -1])
        tp = np.cumsum(tp_fp_score[sort_inds, 0], axis=0)
        fp = np.cumsum(tp_fp_score[sort_inds, 1], axis=0)
        eps = np.finfo(np.float32).eps
        recalls = tp / np.maximum(num_gts[label], eps)
        precisions = tp / np.maximum(tp + fp, eps)
        result[cat_name] = {f"AP@{threshold}": average_precision(recalls, precisions)}
    return result


def cmap(raw_gts, raw_preds, gt_matching, scene_name2token, roi_size, consist=True):
    """`main` from the loaded inputs: {threshold: {category: {"AP@t": AP}}} and the mean AP
    over categories and thresholds. GT is first resampled to 20 points (`get_gts`), then GT
    and predictions to 200 (`prepare_data_multi`)."""
    gts = {
        token: {label: [interp_fixed_num(v, 20) for v in vecs] for label, vecs in gt.items()}
        for token, gt in raw_gts.items()
    }
    num_gts = np.zeros(3)
    denormed_gts, pred_results = {}, {}
    for token, pred in raw_preds.items():
        denormed_gts[token] = {
            label: [interp_fixed_num(v, INTERP_NUM) for v in gts[token][label]]
            for label in CAT2ID.values()
        }
        pred_results[token] = dict(pred)
        pred_results[token]["vectors"] = [
            interp_fixed_num(np.asarray(v).reshape(-1, 2), INTERP_NUM) for v in pred["vectors"]
        ]
        num_gts += np.array([len(gts[token][label]) for label in CAT2ID.values()])
    results = {}
    for threshold in thresholds_for(roi_size):
        records = [
            get_tpfp_from_scene_single(
                scene, consist, scene_name2token, pred_results, denormed_gts, gt_matching, threshold
            )
            for scene in sorted(scene_name2token)
        ]
        results[threshold] = get_map(records, num_gts, threshold)
    total = sum(results[t][name][f"AP@{t}"] for t in results for name in CAT2ID)
    return results, total / (len(CAT2ID) * len(results))
