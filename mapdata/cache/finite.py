"""Finding a non-finite coordinate (NaN, ±inf) in the instance geometry a reader decodes.

The writer refuses such values, but a shard written or edited by other code keeps a valid
sha256 and would otherwise fail far from the cache (a Hungarian matcher, a raster, an int cast)
with no file or sample named. One vectorized `np.isfinite` pass per column (of a decoded
SampleBatch, or per Arrow chunk of a table); the row and the instance are located only once a
bad value is found.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from mapdata.cache.arrow import list_offsets
from mapdata.cache.batch import SampleBatch

# The float32 coordinate columns checked on read: (name, list levels above the coordinates).
GEOMETRY_COLUMNS = {"instance_polyline": 3, "instance_points": 2}


@dataclass(frozen=True)
class NonFinite:
    """Where the first non-finite coordinate is: its column, table row, instance of that
    row, and the value."""

    column: str
    row: int
    instance: int
    value: float

    def problem(self) -> str:
        return (
            f"column {self.column!r}, instance {self.instance}: non-finite coordinate "
            f"{self.value} (the writer refuses these; rebuild the cache)"
        )


def first_non_finite(table: pa.Table) -> NonFinite | None:
    """The first non-finite coordinate of the geometry columns `table` holds, or None."""
    for name, depth in GEOMETRY_COLUMNS.items():
        if name not in table.column_names:
            continue
        first_row = 0
        for chunk in table.column(name).chunks:
            found = _in_chunk(chunk, depth)
            if found is not None:
                row, instance, value = found
                return NonFinite(name, first_row + row, instance, value)
            first_row += len(chunk)
    return None


def first_non_finite_in_batch(batch: SampleBatch) -> NonFinite | None:
    """The first non-finite coordinate of a decoded batch (its row: the batch's sample index),
    or None; the training read path's check, on the flat arrays it already holds."""
    for name, values in (("instance_polyline", batch.vertices), ("instance_points", batch.points)):
        finite = np.isfinite(values)
        if finite.all():
            continue
        index = int(np.argmin(finite.reshape(-1)))
        if name == "instance_polyline":
            instance = int(np.searchsorted(batch.vertex_start, index // 3, side="right")) - 1
        else:
            instance = index // int(np.prod(values.shape[1:]))
        row = int(np.searchsorted(batch.instance_start, instance, side="right")) - 1
        value = float(values.reshape(-1)[index])
        return NonFinite(name, row, instance - int(batch.instance_start[row]), value)
    return None


def _in_chunk(rows: pa.ListArray, depth: int) -> tuple[int, int, float] | None:
    """(row, instance of the row, value) of the first non-finite coordinate, or None."""
    levels = [rows]
    for _ in range(depth - 1):
        levels.append(levels[-1].flatten())
    values = levels[-1].flatten().to_numpy(zero_copy_only=False)
    finite = np.isfinite(values)
    if finite.all():
        return None
    index = int(np.argmin(finite))
    # Walk back up: coordinate -> vertex or point set -> instance -> row.
    item = index // levels[-1].type.list_size
    for level in levels[1:-1]:  # a polyline's vertex lists: vertex -> instance
        item = _parent(level, item)
    row = _parent(rows, item)
    return row, item - int(list_offsets(rows)[row]), float(values[index])


def _parent(lists: pa.ListArray, item: int) -> int:
    """The list of `lists` that holds flattened item `item`."""
    return int(np.searchsorted(list_offsets(lists), item, side="right")) - 1
