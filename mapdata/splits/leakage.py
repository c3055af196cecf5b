"""How much an evaluation split leaks: how close its samples lie to the training samples.

Per evaluation sample: the distance to the nearest training sample of the same city, and
whether it lies inside the ROI (the oriented BEV rectangle) of some training sample, i.e.
whether a training frame saw the ground it stands on. A city without training samples gives
an infinite distance.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from mapdata.splits.tracks import Track

NEAR_M = 5.0  # "within 5 m of a training sample" (Lilja et al., CVPR 2024)


@dataclass(frozen=True)
class SplitLeakage:
    """One split's leakage against its training split: None for a training split itself, and
    the median None when some sample's city has no training sample."""

    split: str
    scenes: int
    samples: int
    share_within_5m: float | None
    share_within_roi: float | None
    median_nearest_m: float | None

    def as_dict(self) -> dict[str, float | int | str | None]:
        return {
            "split": self.split,
            "scenes": self.scenes,
            "samples": self.samples,
            "share_within_5m": self.share_within_5m,
            "share_within_roi": self.share_within_roi,
            "median_nearest_train_m": self.median_nearest_m,
        }


def _within_roi(
    points: np.ndarray, train_xy: np.ndarray, train_yaw: np.ndarray, tree: cKDTree, roi: tuple
) -> np.ndarray:
    """[N] bool: each point inside the oriented ROI rectangle of some training sample."""
    x_min, y_min, x_max, y_max = roi
    reach = math.hypot(max(-x_min, x_max), max(-y_min, y_max))
    inside = np.zeros(len(points), dtype=bool)
    for index, candidates in enumerate(tree.query_ball_point(points, reach)):
        if not candidates:
            continue
        c = np.asarray(candidates)
        offset = points[index] - train_xy[c]
        cos, sin = np.cos(train_yaw[c]), np.sin(train_yaw[c])
        forward = cos * offset[:, 0] + sin * offset[:, 1]
        left = -sin * offset[:, 0] + cos * offset[:, 1]
        inside[index] = bool(
            np.any((forward >= x_min) & (forward <= x_max) & (left >= y_min) & (left <= y_max))
        )
    return inside


def nearest_train_distances(
    train: Sequence[Track], tracks: Sequence[Track], roi: tuple[float, float, float, float]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per scene of `tracks`: distance [N] to the nearest training sample of its city (inf
    when the city has none) and the within-ROI flags [N]."""
    by_city: dict[str, list[Track]] = defaultdict(list)
    for track in train:
        by_city[track.city].append(track)
    index: dict[str, tuple[np.ndarray, np.ndarray, cKDTree]] = {}
    for city, city_tracks in by_city.items():
        xy = np.concatenate([t.xy for t in city_tracks])
        yaw = np.concatenate([t.yaw for t in city_tracks])
        index[city] = (xy, yaw, cKDTree(xy))
    nearest: dict[str, np.ndarray] = {}
    within: dict[str, np.ndarray] = {}
    for track in tracks:
        if track.city not in index or not track.num_samples:
            nearest[track.scene] = np.full(track.num_samples, np.inf)
            within[track.scene] = np.zeros(track.num_samples, dtype=bool)
            continue
        xy, yaw, tree = index[track.city]
        nearest[track.scene] = tree.query(track.xy)[0]
        within[track.scene] = _within_roi(track.xy, xy, yaw, tree, roi)
    return nearest, within


def is_training_split(split: str) -> bool:
    """`train`, `train_a`, `mini_train`: the splits others are measured against."""
    return split.startswith("train") or split.endswith("train")


def split_leakage(
    split: str,
    tracks: Sequence[Track],
    train: Sequence[Track],
    roi: tuple[float, float, float, float],
) -> tuple[SplitLeakage, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """One evaluation split's figures against `train`, and per scene the distances [N] and
    within-ROI flags [N]. Without training samples the shares are 0 and the median None."""
    nearest, within = nearest_train_distances(train, tracks, roi)
    d = np.concatenate([nearest[t.scene] for t in tracks]) if tracks else np.zeros(0)
    w = np.concatenate([within[t.scene] for t in tracks]) if tracks else np.zeros(0, bool)
    finite = d[np.isfinite(d)]
    row = SplitLeakage(
        split=split,
        scenes=len(tracks),
        samples=len(d),
        share_within_5m=float(np.mean(d < NEAR_M)) if len(d) else 0.0,
        share_within_roi=float(np.mean(w)) if len(w) else 0.0,
        median_nearest_m=float(np.median(finite)) if len(finite) == len(d) and len(d) else None,
    )
    return row, nearest, within
