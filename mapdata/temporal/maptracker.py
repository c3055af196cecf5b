"""MapTracker's GT association rule, in our own code, to compare its links with our track ids.

woodfrog/maptracker `tools/tracking/prepare_gt_tracks.py` links the instances of consecutive
frames of a scene: the previous frame's fixed-number points (z = 0) are moved into the current
frame with the relative pose (current_from_global · global_from_previous, SE(3)) and clipped to
the ROI; every instance of both frames is drawn alone on a 200 × 100 canvas (60 m × 30 m:
x along the 200 columns), lines 3 px wide, ped crossings as filled polygons (label 0 is drawn
with `draw_polygons`), and a mask of fewer than 20 pixels is dilated with a 7 × 7 ellipse;
per class, the Hungarian assignment on −IoU links previous i to current j when their IoU is
> 0.01. Differences of this transcription: OpenCV's `fillPoly` stands in for PIL's polygon
fill (a boundary pixel may differ), and the poses are the cache's GT-frame poses (for a
lidar-origin nuScenes cache, the lidar frame with x forward; a rigid change of frame that
leaves the relative motion the same).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from mapdata.types import GTConfig, MapClass, MapSample

CANVAS = (200, 100)  # (columns along x, rows along y)
THICKNESS = 3
SMALL_MASK_PX = 20
DILATION = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
IOU_THRESHOLD = 0.01
# GT frame (x forward, y left) of a lidar-origin cache -> lidar axes: (x, y) -> (-y, x).
GT_TO_LIDAR = np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0, 0, 1, 0], [0, 0, 0, 1]])


def global_from_gt(sample: MapSample, origin: str) -> np.ndarray:
    """4 × 4 pose of the sample's GT frame in the world."""
    pose = np.asarray(sample.ego2global, np.float64)
    if origin == "ego":
        return pose
    return pose @ np.asarray(sample.lidar2ego, np.float64) @ GT_TO_LIDAR


def moved_points(prev: MapSample, curr: MapSample, config: GTConfig) -> np.ndarray:
    """prev's fixed-number points [N, P, 2] in curr's GT frame (z = 0), clipped to the ROI."""
    relative = np.linalg.inv(global_from_gt(curr, config.origin)) @ global_from_gt(
        prev, config.origin
    )
    points = np.asarray(prev.instance_points, np.float64)[..., :2]
    homogeneous = np.concatenate(
        [points, np.zeros(points.shape[:-1] + (1,)), np.ones(points.shape[:-1] + (1,))], axis=-1
    )
    moved = np.einsum("lk,ijk->ijl", relative, homogeneous)[..., :2]
    x_min, y_min, x_max, y_max = config.roi
    return np.stack(
        [np.clip(moved[..., 0], x_min, x_max), np.clip(moved[..., 1], y_min, y_max)], axis=-1
    )


def instance_mask(points: np.ndarray, class_id: int, config: GTConfig) -> np.ndarray:
    """One instance's [P, 2] points drawn alone on the canvas (uint8 0/1)."""
    x_min, y_min, x_max, y_max = config.roi
    columns, rows = CANVAS
    u = (points[:, 0] - x_min) / (x_max - x_min) * columns
    v = (points[:, 1] - y_min) / (y_max - y_min) * rows
    pixels = np.stack([u, v], axis=1).astype(np.int32)  # truncation, as np.int32 of floats
    canvas = np.zeros((rows, columns), np.uint8)
    if class_id == MapClass.PED_CROSSING:
        cv2.fillPoly(canvas, [pixels], 1)
        cv2.polylines(canvas, [pixels], True, 1, 1)
    else:
        cv2.polylines(canvas, [pixels], False, 1, THICKNESS)
    if canvas.sum() < SMALL_MASK_PX:
        canvas = cv2.dilate(canvas, DILATION, iterations=1)
    return canvas


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = int(np.logical_and(a, b).sum())
    return 0.0 if inter == 0 else inter / int(np.logical_or(a, b).sum())


def maptracker_links(prev: MapSample, curr: MapSample, config: GTConfig) -> np.ndarray:
    """For each instance of `curr`, the index of the `prev` instance MapTracker links it to,
    or -1 (a new element)."""
    moved = moved_points(prev, curr, config)
    links = np.full(curr.num_instances, -1, np.int64)
    prev_classes, curr_classes = prev.instance_class.tolist(), curr.instance_class.tolist()
    for class_id in sorted(set(prev_classes) & set(curr_classes)):
        sources = [i for i, c in enumerate(prev_classes) if c == class_id]
        targets = [j for j, c in enumerate(curr_classes) if c == class_id]
        old = [instance_mask(moved[i], class_id, config) for i in sources]
        new = [
            instance_mask(np.asarray(curr.instance_points[j], np.float64)[:, :2], class_id, config)
            for j in targets
        ]
        cost = np.array([[-_iou(a, b) for b in new] for a in old])
        for r, c in zip(*linear_sum_assignment(cost), strict=True):
            if -cost[r, c] > IOU_THRESHOLD:
                links[targets[c]] = sources[r]
    return links


def our_links(prev: MapSample, curr: MapSample) -> np.ndarray:
    """For each instance of `curr`, the `prev` instance with the same track id, or -1."""
    assert prev.instance_track_id is not None and curr.instance_track_id is not None
    position = {int(t): i for i, t in enumerate(prev.instance_track_id.tolist())}
    return np.array(
        [position.get(int(t), -1) for t in curr.instance_track_id.tolist()], dtype=np.int64
    )
