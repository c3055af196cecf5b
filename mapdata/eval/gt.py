"""Evaluation GT from a cache directory: per sample, class ids and polylines.

Reads only the columns the metric needs (sample_id, instance_class, instance_polyline: the
stored float32 x, y, z vertices) through `mapdata.cache.reader.MapCache`, in the cache's row
order. A cache is "3D" when some selected GT vertex has z != 0 (AV2 keeps the map's heights;
nuScenes maps are 2D and stored with z = 0): that is where 3D scoring means something.
`cache_config` reads only the manifest (the ROI a protocol's thresholds depend on) and
`read_nearest_train` only the `nearest_train_m` column (`evaluate_map --by-leakage`), so that
`evaluate_map` can refuse an input before the expensive reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from mapdata.cache.manifest import MANIFEST_NAME, Manifest
from mapdata.cache.reader import MapCache
from mapdata.errors import InputError
from mapdata.eval.columns import list_column, nested_lines_column
from mapdata.eval.evaluator import GTFrame
from mapdata.types import GTConfig

GT_COLUMNS = ("sample_id", "instance_class", "instance_polyline")


@dataclass(frozen=True)
class GTSelection:
    """The evaluated GT frames (polylines [K, 3]: x, y, z), the ids of every frame of the
    cache (selected or not), the cache's classes (its config's: the classes `evaluate_map`
    scores by default), and whether the selected GT has any z != 0 (a 3D cache)."""

    frames: dict[str, GTFrame]
    cache_ids: frozenset[str]
    classes: tuple[str, ...]
    has_z: bool


def load_gt(
    cache_dir: str | Path, *, interval: int = 1, interval_scope: str = "split", dims: int = 2
) -> dict[str, GTFrame]:
    """{sample_id: (classes int64 [N], N polylines [K, dims] float64)} of the selected samples
    (dims 2: x, y; 3: x, y, z).

    `interval` / `interval_scope` select frames as `MapCache` does: by default every k-th
    frame of the whole split by timestamp (the AV2 baseline validates on every 4th).
    """
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    frames = read_gt(cache_dir, interval=interval, interval_scope=interval_scope).frames
    if dims == 3:
        return frames
    return {
        sid: (classes, [line[:, :2] for line in lines]) for sid, (classes, lines) in frames.items()
    }


def read_gt(
    cache_dir: str | Path, *, interval: int = 1, interval_scope: str = "split"
) -> GTSelection:
    """`load_gt`'s frames, the cache's frame ids and classes. The reader already refuses a
    cache with a repeated sample id."""
    path = str(cache_dir)
    cache = MapCache(
        cache_dir, interval=interval, interval_scope=interval_scope, columns=list(GT_COLUMNS)
    )
    table = cache.read_columns(list(GT_COLUMNS))
    sample_ids = [str(s) for s in table["sample_id"].to_pylist()]
    class_start, class_id = list_column(table, "instance_class", pa.int64(), path, sample_ids)
    lines = nested_lines_column(table, "instance_polyline", 3, path, sample_ids)
    classes_per_row = np.diff(class_start)
    mismatch = np.flatnonzero(classes_per_row != lines.row_counts())
    if len(mismatch):
        row = int(mismatch[0])
        raise InputError(
            path,
            sample_ids[row],
            f"{classes_per_row[row]} instance classes but {lines.row_counts()[row]} polylines",
        )
    classes = np.split(class_id, class_start[1:-1])
    polylines = lines.split_rows(3)
    frames = {sid: (classes[row], polylines[row]) for row, sid in enumerate(sample_ids)}
    has_z = bool(np.any(lines.vertices[:, 2] != 0.0))
    return GTSelection(frames, frozenset(cache.all_sample_ids), cache.config.classes, has_z)


def cache_config(cache_dir: str | Path) -> GTConfig:
    """The GT config of a cache, from its manifest alone (InputError when there is none)."""
    return Manifest.load(Path(cache_dir) / MANIFEST_NAME).config


def read_nearest_train(
    cache_dir: str | Path, *, interval: int = 1, interval_scope: str = "split"
) -> dict[str, float | None]:
    """{sample_id: nearest_train_m} of the selected samples (None where not recorded: a
    format-2 cache, or one prepared without --nearest-train)."""
    cache = MapCache(
        cache_dir,
        interval=interval,
        interval_scope=interval_scope,
        columns=["sample_id", "nearest_train_m"],
    )
    table = cache.read_columns(["sample_id", "nearest_train_m"])
    sample_ids = [str(s) for s in table["sample_id"].to_pylist()]
    return dict(zip(sample_ids, table["nearest_train_m"].to_pylist(), strict=True))
