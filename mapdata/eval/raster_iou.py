"""Per-class mask IoU of rasterized predictions against the cache's masks (HDMapNet's IoU).

The rule, as StreamMapNet's `plugin/datasets/evaluation/raster_eval.py` (`RasterEvaluate
.evaluate`) and HDMapNet's `evaluate_json.py` (`get_batch_iou`, summed over the loader)
apply it: per class, the intersections and unions of the binary masks are summed over every
evaluated frame, and IoU = sum intersection / (sum union + 1e-7) (StreamMapNet's guard; a
class that neither predictions nor GT ever paint gets 0). A frame without predictions has an
empty predicted mask. HDMapNet draws every predicted line whatever its confidence; so do we,
unless a minimum score is given.

Predictions are drawn with mapdata's own rasterizer (`mapdata.raster.rasterize`) and the
cache's raster config, the same call that drew the cached GT masks: same resolution, line
thickness, sub-pixel precision, and crossings filled when the cache fills them (a predicted
crossing counts as closed when its first and last points are equal). The references draw
their own GT and predictions with OpenCV thick lines of truncated integer coordinates
(HDMapNet: 5 px at 0.15 m; StreamMapNet: its config's thickness), so absolute IoUs are not
comparable across those pipelines; the rule is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from mapdata.cache.reader import MapCache
from mapdata.errors import InputError
from mapdata.eval.evaluator import PredFrame
from mapdata.raster import rasterize
from mapdata.types import ALL_CLASS_NAMES, GTConfig

IOU_EPSILON = 1e-7  # StreamMapNet's guard: intersect / (union + 1e-7)


def raster_iou(
    cache_dir: str | Path,
    pred: Mapping[str, PredFrame],
    classes: Sequence[str],
    *,
    interval: int = 1,
    interval_scope: str = "split",
    min_score: float | None = None,
) -> dict[str, float]:
    """{class name: IoU} over the selected frames of the cache, for `classes` (names, in
    id order). InputError for a cache with one merged mask channel or a frame without a mask.
    Predictions with a score below `min_score` (when given) are not drawn."""
    cache = MapCache(
        cache_dir,
        interval=interval,
        interval_scope=interval_scope,
        columns=["sample_id"],
        with_mask=True,
    )
    config = cache.config
    check_per_class_masks(config, cache_dir)
    channels = [ALL_CLASS_NAMES.index(name) for name in classes]
    intersection = np.zeros(len(channels), np.int64)
    union = np.zeros(len(channels), np.int64)
    for sample in cache:
        if sample.mask is None:
            raise InputError(
                cache_dir, sample.sample_id, "sample has no mask (the cache was written without)"
            )
        gt_mask = sample.mask[channels].astype(bool)
        pred_mask = prediction_mask(pred.get(sample.sample_id), config, min_score)[channels]
        intersection += np.count_nonzero(gt_mask & pred_mask, axis=(1, 2))
        union += np.count_nonzero(gt_mask | pred_mask, axis=(1, 2))
    return {
        name: float(intersection[i]) / (float(union[i]) + IOU_EPSILON)
        for i, name in enumerate(classes)
    }


def check_per_class_masks(config: GTConfig, source: str | Path) -> None:
    """InputError when the cache's masks are one merged channel (no per-class IoU); cheap, so
    `evaluate_map` calls it before the evaluation."""
    if config.merged_mask:
        raise InputError(
            source, None, "the cache's masks are one merged channel: no per-class raster IoU"
        )


def prediction_mask(
    frame: PredFrame | None, config: GTConfig, min_score: float | None
) -> np.ndarray:
    """bool [C, H, W] of one frame's predictions, drawn as the cache's GT masks are."""
    if frame is None:
        return np.zeros(config.raster_shape, bool)
    class_id, score, polylines = frame
    keep = np.arange(len(polylines))
    if min_score is not None:
        keep = np.flatnonzero(np.asarray(score) >= min_score)
    lines = [np.asarray(polylines[i], np.float64) for i in keep.tolist()]
    closed = [len(line) > 2 and bool(np.array_equal(line[0], line[-1])) for line in lines]
    return rasterize(np.asarray(class_id)[keep], lines, closed, config).astype(bool)
