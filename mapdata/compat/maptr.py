"""A cached sample as MapTRv2's data pipeline hands it to its head.

MapTRv2 (hustvl/MapTR, maptrv2 configs) gives its head, per sample: `gt_labels_3d` (class ids,
grouped by class in the order divider, ped_crossing, boundary, centerline: label 3, the
baseline's `CLASS2LABEL`, is our class id 3), the `maptr_v2` orderings
(`LiDARInstanceLines.shift_fixed_num_sampled_points_v2`: [N, num_points - 1, num_points, 2],
metric, clamped to the patch, padded with -10000; a centerline gets its forward ordering only,
as the baseline's `_v2` special-cases label 3) in that code base's axes, and a one-channel
BEV mask drawn with truncated integer pixel coordinates. docs/cache.md lists every difference
from our own masks. Our orderings are deterministic where the baseline samples ring rotations
at random (docs/gt_rules.md, "Permutation-equivalent GT").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from mapdata.converters.profile import DatasetProfile
from mapdata.converters.registry import dataset_names, get_profile
from mapdata.permute import permute
from mapdata.types import ORDERINGS, PAD_VALUE, GTConfig, MapClass, MapSample

if TYPE_CHECKING:  # torch loads in `maptr_targets` only: the export and the layout need none
    import torch

# MapTRv2's thickness of the auxiliary BEV mask lines (VectorizedLocalMap's default).
MAPTR_MASK_THICKNESS = 3


@dataclass(frozen=True)
class MapTRLayout:
    """The axes and BEV canvas MapTRv2 uses for one dataset.

    `pc_range` is (x_min, y_min, x_max, y_max) in MapTR's own axes; `canvas_size` is
    (bev_h, bev_w), the mask's rows and columns.
    """

    dataset: str
    pc_range: tuple[float, float, float, float]
    canvas_size: tuple[int, int]

    @property
    def profile(self) -> DatasetProfile:
        return get_profile(self.dataset)

    @property
    def patch_size(self) -> tuple[float, float]:
        """(patch_h, patch_w) = (y extent, x extent) in MapTR's axes, as the baseline names it."""
        x_min, y_min, x_max, y_max = self.pc_range
        return y_max - y_min, x_max - x_min

    def from_gt_frame(self, xy: np.ndarray) -> np.ndarray:
        """Our GT frame (x forward, y left) to MapTR's axes: nuScenes (x right, y forward) is
        (-y, x); AV2 keeps (x forward, y left) (the dataset profile's `maptr_axes`)."""
        return self.profile.to_maptr_axes(xy)


def maptr_layout(dataset: str, config: GTConfig) -> MapTRLayout:
    """The MapTRv2 layout matching `config`'s ROI and resolution (defaults: nuScenes
    pc_range (-15, -30, 15, 30) on a 200 x 100 canvas; AV2 (-30, -15, 30, 15) on 100 x 200)."""
    x_min, y_min, x_max, y_max = config.roi
    if x_min != -x_max or y_min != -y_max:
        raise ValueError(f"MapTR's patch is centred on the origin; ROI {config.roi} is not")
    height = round((x_max - x_min) / config.resolution)
    width = round((y_max - y_min) / config.resolution)
    if dataset not in dataset_names():
        raise ValueError(
            f"no MapTRv2 layout for dataset {dataset!r} ({' or '.join(dataset_names())})"
        )
    if get_profile(dataset).maptr_axes == "right_forward":  # MapTR x = our -y
        return MapTRLayout(dataset, (-y_max, -x_max, y_max, x_max), (height, width))
    return MapTRLayout(dataset, (-x_max, -y_max, x_max, y_max), (width, height))


@dataclass(frozen=True)
class MapTRTargets:
    """labels int64 [N]; orderings float32 [N, P, num_points, 2] (P = num_points - 1 for
    maptr_v2, metric, MapTR axes, padded with -10000); mask uint8 [1, bev_h, bev_w]; instance
    order as MapTR's."""

    labels: torch.Tensor
    orderings: torch.Tensor
    mask: torch.Tensor
    layout: MapTRLayout


def maptr_mask(
    polylines: list[np.ndarray], layout: MapTRLayout, thickness: int = MAPTR_MASK_THICKNESS
) -> np.ndarray:
    """One-channel mask as MapTRv2's `line_ego_to_mask` draws it: MapTR-axes metres scaled by
    canvas/patch, shifted by half the canvas, truncated to int32, polylines of `thickness`."""
    bev_h, bev_w = layout.canvas_size
    patch_h, patch_w = layout.patch_size
    scale = np.array([bev_w / patch_w, bev_h / patch_h])
    shift = np.array([bev_w / 2, bev_h / 2])
    mask = np.zeros((1, bev_h, bev_w), dtype=np.uint8)
    for line in polylines:
        pixels = (layout.from_gt_frame(line[:, :2]) * scale + shift).astype(np.int32)
        cv2.polylines(mask[0], [pixels], False, color=1, thickness=thickness)
    return mask


def maptr_targets(
    sample: MapSample,
    config: GTConfig,
    dataset: str | None = None,
    *,
    ordering: str = "maptr_v2",
) -> MapTRTargets:
    """What MapTRv2's pipeline hands its head for this cached sample (2D). `ordering` is the
    orderings mode (MapTRv2's own is maptr_v2, where a centerline keeps only its forward
    ordering; "full", the baseline's v4, gives P = 2 (num_points - 1) and both directions).
    The mask is one channel of every instance, centerlines included (the baseline's
    one-class `aux_seg` mask draws every kept instance)."""
    import torch

    if ordering not in ORDERINGS:
        raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")
    layout = maptr_layout(dataset or sample.dataset, config)
    order = np.argsort(sample.instance_class, kind="stable")  # grouped by class, as MapTR
    polylines = [sample.instance_polyline[i].astype(np.float64) for i in order]
    closed = sample.instance_closed[order]
    orderings, valid = permute(
        [line[:, :2] for line in polylines], closed, config.num_points, ordering, config.roi
    )
    labels = sample.instance_class[order].astype(np.int64)
    if ordering == "maptr_v2":
        valid[labels == MapClass.CENTERLINE, 1:] = False
    mapped = np.where(valid[..., None, None], layout.from_gt_frame(orderings), PAD_VALUE)
    return MapTRTargets(
        labels=torch.from_numpy(labels),
        orderings=torch.from_numpy(mapped.astype(np.float32)),
        mask=torch.from_numpy(maptr_mask(polylines, layout)),
        layout=layout,
    )
