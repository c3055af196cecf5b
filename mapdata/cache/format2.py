"""The columns format 2 added: what an info-pickle export needs and the cache cannot derive.

`camera_ego2global` (global_from_ego at each image's own timestamp) and `camera_token` (the
dataset's image record id) are lists aligned with `cameras`, null for a sample whose cameras
lack them; `lidar_path`, `prev_sample_id` and `next_sample_id` are strings, null where not
recorded. Shards of format 1 have none of them: they read as null, i.e. None.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa

from mapdata.cache.arrow import column_array, fixed_list, fixed_values, list_offsets, offsets_array
from mapdata.types import MapSample

FORMAT_2_FIELDS: tuple[tuple[str, pa.DataType], ...] = (
    ("camera_ego2global", pa.list_(pa.list_(pa.float64(), 16))),
    ("camera_token", pa.list_(pa.string())),
    ("lidar_path", pa.string()),
    ("prev_sample_id", pa.string()),
    ("next_sample_id", pa.string()),
)
FORMAT_2_COLUMNS = tuple(name for name, _ in FORMAT_2_FIELDS)
SAMPLE_STRING_COLUMNS = ("lidar_path", "prev_sample_id", "next_sample_id")


def camera_field_array(
    samples: Sequence[MapSample], name: str, value_type: pa.DataType
) -> pa.ListArray:
    """Per sample, one camera attribute (`ego2global` or `token`) aligned with `cameras`; null
    for a sample whose cameras lack it (a sample without cameras gets an empty list)."""
    valid = [all(getattr(c, name) is not None for c in s.cameras) for s in samples]
    chosen = [c for s, ok in zip(samples, valid, strict=True) if ok for c in s.cameras]
    if name == "ego2global":
        poses = np.array([np.asarray(c.ego2global, np.float64) for c in chosen]).reshape(-1, 16)
        values: pa.Array = fixed_list(poses, 16, pa.float64())
    else:
        values = pa.array([c.token for c in chosen], value_type)
    counts = [len(s.cameras) if ok else 0 for s, ok in zip(samples, valid, strict=True)]
    mask = pa.array([not ok for ok in valid], pa.bool_())
    return pa.ListArray.from_arrays(offsets_array(counts), values, mask=mask)


def format2_arrays(samples: Sequence[MapSample]) -> dict[str, pa.Array]:
    """The format-2 columns of these samples."""
    columns: dict[str, pa.Array] = {
        "camera_ego2global": camera_field_array(samples, "ego2global", pa.float64()),
        "camera_token": camera_field_array(samples, "token", pa.string()),
    }
    for name in SAMPLE_STRING_COLUMNS:
        columns[name] = pa.array([getattr(s, name) for s in samples], pa.string())
    return columns


def camera_values(
    table: pa.Table, name: str, camera_offsets: np.ndarray, decode: str
) -> list[object] | None:
    """One value per camera of the table's rows from a per-camera list column (None for the
    cameras of a row whose list is null); None when the table lacks the column."""
    if name not in table.column_names:
        return None
    array = column_array(table, name)
    offsets = list_offsets(array)
    valid = np.asarray(array.is_valid())
    if decode == "pose":
        flat = array.flatten()
        items: list[object] = list(fixed_values(flat, (-1, 4, 4))) if len(flat) else []
    else:
        items = array.flatten().to_pylist()
    values: list[object] = []
    for i in range(len(array)):
        count = int(camera_offsets[i + 1] - camera_offsets[i])
        if not valid[i]:
            values.extend([None] * count)
            continue
        row = items[offsets[i] : offsets[i + 1]]
        if len(row) != count:
            raise ValueError(f"row {i}: {name} has {len(row)} entries for {count} cameras")
        values.extend(row)
    return values
