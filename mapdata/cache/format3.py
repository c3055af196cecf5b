"""The columns format 3 added: what the splits know about a sample, and the instances' track ids.

`nearest_train_m` (float64, null where not computed): metres from the sample's ego position to
the nearest sample of its split set's training split in the same city, +inf where that city
has none. `instance_track_id` (list<int64>, aligned with `instance_class`, null where not
recorded): the id of each instance's map element within its scene (docs/tracks.md). Shards of
older formats lack them: they read as None.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pyarrow as pa

from mapdata.cache.arrow import column_array, list_offsets, offsets_array
from mapdata.types import MapSample

FORMAT_3_FIELDS: tuple[tuple[str, pa.DataType], ...] = (
    ("nearest_train_m", pa.float64()),
    ("instance_track_id", pa.list_(pa.int64())),
)
FORMAT_3_COLUMNS = tuple(name for name, _ in FORMAT_3_FIELDS)


def check_format3(sample: MapSample) -> str | None:
    """The problem with the sample's format-3 fields, or None."""
    value = sample.nearest_train_m
    if value is not None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"nearest_train_m must be a float or None, got {type(value).__name__}"
        if math.isnan(value) or value < 0:
            return f"nearest_train_m must be >= 0 (or +inf), got {value}"
    return _track_id_problem(sample)


def _track_id_problem(sample: MapSample) -> str | None:
    ids = sample.instance_track_id
    if ids is None:
        return None
    n = sample.num_instances
    if not (isinstance(ids, np.ndarray) and ids.dtype == np.int64 and ids.shape == (n,)):
        return f"instance_track_id must be an int64 [{n}] array or None"
    if len(np.unique(ids)) != n:
        return "instance_track_id repeats an id within the sample (ids are unique per frame)"
    return None


def format3_arrays(samples: Sequence[MapSample]) -> dict[str, pa.Array]:
    """The format-3 columns of these samples."""
    values = [None if s.nearest_train_m is None else float(s.nearest_train_m) for s in samples]
    recorded = [s.instance_track_id is not None for s in samples]
    ids = [s.instance_track_id for s in samples if s.instance_track_id is not None]
    counts = [len(s.instance_track_id) if s.instance_track_id is not None else 0 for s in samples]
    flat = np.concatenate(ids) if ids else np.zeros(0, np.int64)
    track_ids = pa.ListArray.from_arrays(
        offsets_array(counts),
        pa.array(flat.astype(np.int64, copy=False), pa.int64()),
        mask=pa.array([not r for r in recorded], pa.bool_()),
    )
    return {"nearest_train_m": pa.array(values, pa.float64()), "instance_track_id": track_ids}


def format3_values(table: pa.Table, num_rows: int) -> list[float | None]:
    """`nearest_train_m` per row (None where null or where the table lacks the column)."""
    if "nearest_train_m" not in table.column_names:
        return [None] * num_rows
    return column_array(table, "nearest_train_m").to_pylist()


def track_id_values(table: pa.Table, num_rows: int) -> list[np.ndarray | None]:
    """`instance_track_id` per row as int64 arrays (None where null or where the table lacks
    the column: a cache written before format 3 recorded ids)."""
    if "instance_track_id" not in table.column_names:
        return [None] * num_rows
    array = column_array(table, "instance_track_id")
    offsets = list_offsets(array)
    flat = array.flatten().to_numpy(zero_copy_only=False).astype(np.int64, copy=False)
    valid = np.asarray(array.is_valid())
    return [flat[offsets[i] : offsets[i + 1]] if valid[i] else None for i in range(num_rows)]
