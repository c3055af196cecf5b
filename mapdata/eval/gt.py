"""Evaluation GT from a cache directory: per sample, class ids and 2D polylines.

Reads only the columns the metric needs (sample_id, instance_class, instance_polyline; x, y of
the stored float32 vertices) through `mapdata.cache.reader.MapCache`, in the cache's row order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from mapdata.cache.reader import MapCache
from mapdata.errors import InputError
from mapdata.eval.columns import list_column, nested_lines_column
from mapdata.eval.evaluator import GTFrame

GT_COLUMNS = ("sample_id", "instance_class", "instance_polyline")


@dataclass(frozen=True)
class GTSelection:
    """The evaluated GT frames, and the ids of every frame of the cache (selected or not)."""

    frames: dict[str, GTFrame]
    cache_ids: frozenset[str]


def load_gt(
    cache_dir: str | Path, *, interval: int = 1, interval_scope: str = "split"
) -> dict[str, GTFrame]:
    """{sample_id: (classes int64 [N], N polylines [K, 2] float64)} of the selected samples.

    `interval` / `interval_scope` select frames as `MapCache` does: by default every k-th
    frame of the whole split by timestamp (the AV2 baseline validates on every 4th).
    """
    return read_gt(cache_dir, interval=interval, interval_scope=interval_scope).frames


def read_gt(
    cache_dir: str | Path, *, interval: int = 1, interval_scope: str = "split"
) -> GTSelection:
    """`load_gt`'s frames and the cache's frame ids. The reader already refuses a cache with
    a repeated sample id."""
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
    polylines = lines.split_rows(2)
    frames = {sid: (classes[row], polylines[row]) for row, sid in enumerate(sample_ids)}
    return GTSelection(frames, frozenset(cache.all_sample_ids))
