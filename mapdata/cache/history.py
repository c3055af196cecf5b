"""Earlier frames in the current frame: `MapDataset(history=k)`'s reader and collate keys.

For every sample of a dataset, its k previous frames are the k frames before it in the same
scene among the dataset's frames (after the `interval` selection), by timestamp. Their
instances (vertices and fixed-number points) are moved into the current sample's GT frame
with current_from_previous = gt_from_global(current) · gt_from_global(previous)⁻¹
(`mapdata.gt_frame` with the dataset profile's `gt_pose`: AV2's full SE(3) ego frame,
nuScenes' yaw-only ego or lidar frame; a dataset without a profile: yaw-only), in
float64 and without clipping (a moved point may lie outside the ROI). Frames before the
scene's start are invalid: no instances, identity pose. Track ids come along when every row of
the cache has them (cache format 3, `instance_track_id`).

Poses (and track ids) of every frame are read once when the dataset opens (a 4 × 4 per frame,
an int64 per instance); a batch and its previous frames are read in one call of the cache's
batch reader (a previous frame mostly sits in its sample's row group).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from mapdata.cache.arrow import column_array, list_offsets
from mapdata.cache.batch import SampleBatch
from mapdata.cache.reader import MapCache
from mapdata.cache.schema import COLUMN_NAMES
from mapdata.cache.sequence import scene_runs
from mapdata.converters.registry import find_profile
from mapdata.gt_frame import current_from_previous, gt_from_global
from mapdata.types import GTConfig

TRACK_COLUMN = "instance_track_id"


def previous_positions(
    scene_ids: list[str] | np.ndarray, timestamps_ns: np.ndarray, k: int
) -> np.ndarray:
    """int64 [L, k]: column j holds the position of the (j + 1)-th frame before each one in its
    scene by time, -1 where the scene has none."""
    previous = np.full((len(scene_ids), k), -1, np.int64)
    for run in scene_runs(scene_ids, timestamps_ns):
        for j in range(1, min(k, len(run) - 1) + 1):
            previous[run[j:], j - 1] = run[:-j]
    return previous


@dataclass(frozen=True)
class HistoryBatch:
    """The k previous frames of B samples, moved into each sample's GT frame.

    Slot b * k + j is the (j + 1)-th previous frame of sample b; its instances are
    `instance_start[s] : instance_start[s + 1]` (none where `valid` is false), instance i's
    vertices `vertex_start[i] : vertex_start[i + 1]` of `vertices`. Track ids are None when the
    cache has none; `current_track_id` is that of the B samples' own instances.
    """

    valid: np.ndarray  # bool [B, k]
    current_from_previous: np.ndarray  # float64 [B, k, 4, 4]
    instance_start: np.ndarray  # int64 [B * k + 1]
    instance_class: np.ndarray  # int8 [N]
    instance_closed: np.ndarray  # bool [N]
    vertex_start: np.ndarray  # int64 [N + 1]
    vertices: np.ndarray  # float64 [V, 3], current GT frame
    points: np.ndarray  # float64 [N, num_points, 3], current GT frame
    track_id: np.ndarray | None  # int64 [N]
    current_track_id: np.ndarray | None  # int64 [instances of the B samples]


class HistoryReader:
    """The previous frames of a cache's samples (its `interval` selection), `k` per sample."""

    def __init__(self, cache: MapCache, k: int) -> None:
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"history must be an int >= 1, got {k!r}")
        self.cache = cache
        self.k = k
        profile = find_profile(str(cache.manifest["dataset"]))
        gt_pose = "yaw" if profile is None else profile.gt_pose
        table = cache.read_columns(["ego2global", "lidar2ego"])
        poses = [
            column_array(table, name).flatten().to_numpy().reshape(-1, 4, 4)
            for name in ("ego2global", "lidar2ego")
        ]
        origin = cache.config.origin
        self.gt_from_global = np.array(
            [
                gt_from_global(e, lidar, gt_pose=gt_pose, origin=origin)
                for e, lidar in zip(*poses, strict=True)
            ]
        ).reshape(-1, 4, 4)
        self.previous = previous_positions(cache.scene_ids, cache.timestamps_ns, k)
        self._track_start, self._track_id = _read_track_ids(cache)

    @property
    def has_track_ids(self) -> bool:
        return self._track_id is not None

    def track_ids(self, positions: np.ndarray) -> np.ndarray | None:
        """The track ids of these samples' instances, end to end (None without ids)."""
        if self._track_id is None:
            return None
        starts, ends = self._track_start[positions], self._track_start[positions + 1]
        return np.concatenate(
            [
                np.zeros(0, np.int64),
                *(self._track_id[a:b] for a, b in zip(starts, ends, strict=True)),
            ]
        )

    def read(self, indices: Any) -> HistoryBatch:
        """The previous frames of the samples at these dataset positions."""
        return self.read_with_current(indices)[1]

    def read_with_current(self, indices: Any) -> tuple[SampleBatch, HistoryBatch]:
        """The samples at these dataset positions (`MapCache.read_batch`) and their previous
        frames, read in one call: a previous frame mostly sits in its sample's row group."""
        positions = np.asarray(indices, np.int64).reshape(-1)
        positions = np.where(positions < 0, positions + len(self.cache), positions)
        previous = self.previous[positions]  # [B, k]
        valid = previous >= 0
        poses = np.broadcast_to(np.eye(4), (*previous.shape, 4, 4)).copy()
        current = self.gt_from_global[positions][:, None]
        poses[valid] = current_from_previous(
            np.broadcast_to(current, poses.shape)[valid], self.gt_from_global[previous[valid]]
        )
        earlier = previous[valid]
        current_batch, frames = _split(
            self.cache.read_batch(np.concatenate([positions, earlier])), len(positions)
        )
        counts = np.zeros(previous.size, np.int64)
        counts[np.flatnonzero(valid.ravel())] = frames.instance_counts
        instance_start = np.concatenate(([0], np.cumsum(counts)))
        slot_pose = poses.reshape(-1, 4, 4)[np.repeat(np.arange(previous.size), counts)]
        vertex_pose = np.repeat(slot_pose, np.diff(frames.vertex_start), axis=0)
        return current_batch, HistoryBatch(
            valid=valid,
            current_from_previous=poses,
            instance_start=instance_start,
            instance_class=frames.instance_class,
            instance_closed=frames.instance_closed,
            vertex_start=frames.vertex_start,
            vertices=_move_each(frames.vertices, vertex_pose),
            points=_move_each(frames.points, slot_pose[:, None]),
            track_id=self.track_ids(earlier),
            current_track_id=self.track_ids(positions),
        )


def _split(batch: SampleBatch, count: int) -> tuple[SampleBatch, SampleBatch]:
    """The first `count` samples of a batch and the rest, as two batches."""
    cut = int(batch.instance_start[count])
    vertex_cut = int(batch.vertex_start[cut])
    masks = batch.masks
    head = SampleBatch(
        sample_ids=batch.sample_ids[:count],
        instance_start=batch.instance_start[: count + 1],
        instance_class=batch.instance_class[:cut],
        instance_closed=batch.instance_closed[:cut],
        vertex_start=batch.vertex_start[: cut + 1],
        vertices=batch.vertices[:vertex_cut],
        points=batch.points[:cut],
        masks=None if masks is None else masks[:count],
    )
    tail = SampleBatch(
        sample_ids=batch.sample_ids[count:],
        instance_start=batch.instance_start[count:] - cut,
        instance_class=batch.instance_class[cut:],
        instance_closed=batch.instance_closed[cut:],
        vertex_start=batch.vertex_start[cut:] - vertex_cut,
        vertices=batch.vertices[vertex_cut:],
        points=batch.points[cut:],
        masks=None if masks is None else masks[count:],
    )
    return head, tail


def _move_each(points: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """float64 points [..., 3], each moved by its own transform (broadcast [..., 4, 4])."""
    xyz = np.asarray(points, np.float64)
    rotated = np.einsum("...ij,...j->...i", transforms[..., :3, :3], xyz)
    return rotated + transforms[..., :3, 3]


def _read_track_ids(cache: MapCache) -> tuple[np.ndarray, np.ndarray | None]:
    """Per selected row, where its instances' ids start in one flat int64 array; (offsets,
    None) when the cache's format has no ids or some row lacks them."""
    empty = np.zeros(len(cache) + 1, np.int64)
    if TRACK_COLUMN not in COLUMN_NAMES:
        return empty, None
    array = column_array(cache.read_columns([TRACK_COLUMN]), TRACK_COLUMN)
    if array.null_count:
        return empty, None
    flat = array.flatten().to_numpy(zero_copy_only=False).astype(np.int64, copy=False)
    return list_offsets(array), flat


def collate_history(
    history: HistoryBatch,
    current: SampleBatch,
    config: GTConfig,
    *,
    normalize: bool,
    dims: int,
) -> dict[str, Any]:
    """The history keys of a collated batch (B samples, k frames, Nh = most instances of one
    previous frame, at least 1; docs/cache.md, "Earlier frames"):

    "history_valid" bool [B, k]; "history_pose" float64 [B, k, 4, 4] (current_from_previous);
    "history_classes" int64 [B, k, Nh] (-1 padded); "history_instance_valid" bool [B, k, Nh];
    "history_points" float32 [B, k, Nh, num_points, dims] (normalized by the ROI like
    "points" when `normalize`; padded 0); "history_polylines" list [B] of list [k] of
    float32 tensors [K, dims] (likewise). With track ids: "history_track_id" int64
    [B, k, Nh] and "track_id" int64 [B, Nmax] of the current instances (-1 padded).
    """
    size, k = history.valid.shape
    counts = np.diff(history.instance_start)
    n_max = max(1, int(counts.max(initial=0)))
    where = np.flatnonzero((np.arange(n_max)[None, :] < counts[:, None]).ravel())
    classes = np.full(size * k * n_max, -1, np.int64)
    classes[where] = history.instance_class
    points = np.zeros((size * k * n_max, config.num_points, dims), np.float32)
    moved = _scaled(history.points[..., :dims], config, normalize)
    points[where] = moved
    vertices = _scaled(history.vertices[:, :dims], config, normalize)
    lines = np.split(vertices, history.vertex_start[1:-1]) if len(vertices) else []
    tensors = [torch.from_numpy(line) for line in lines]
    start = history.instance_start
    polylines = [
        [tensors[start[s * k + j] : start[s * k + j + 1]] for j in range(k)] for s in range(size)
    ]
    collated: dict[str, Any] = {
        "history_valid": torch.from_numpy(history.valid.copy()),
        "history_pose": torch.from_numpy(history.current_from_previous.copy()),
        "history_classes": torch.from_numpy(classes.reshape(size, k, n_max)),
        "history_instance_valid": torch.from_numpy((classes >= 0).reshape(size, k, n_max)),
        "history_points": torch.from_numpy(points.reshape(size, k, n_max, config.num_points, dims)),
        "history_polylines": polylines,
    }
    if history.track_id is not None and history.current_track_id is not None:
        ids = np.full(size * k * n_max, -1, np.int64)
        ids[where] = history.track_id
        collated["history_track_id"] = torch.from_numpy(ids.reshape(size, k, n_max))
        own = current.instance_counts
        own_max = max(1, int(own.max(initial=0)))
        current_ids = np.full(size * own_max, -1, np.int64)
        current_ids[np.flatnonzero((np.arange(own_max)[None, :] < own[:, None]).ravel())] = (
            history.current_track_id
        )
        collated["track_id"] = torch.from_numpy(current_ids.reshape(size, own_max))
    return collated


def _scaled(points: np.ndarray, config: GTConfig, normalize: bool) -> np.ndarray:
    """float32 copies of GT-frame points, x and y normalized to [0, 1] by the ROI when asked
    (as `collate_batch` does; z stays metric)."""
    out = np.asarray(points, np.float64).copy()
    if normalize:
        x_min, y_min, x_max, y_max = config.roi
        out[..., 0] = (out[..., 0] - x_min) / (x_max - x_min)
        out[..., 1] = (out[..., 1] - y_min) / (y_max - y_min)
    return out.astype(np.float32)
