"""The columns format 3 added: what the splits know about a sample.

`nearest_train_m` (float64, null where not computed): metres from the sample's ego position to
the nearest sample of its split set's training split in the same city, +inf where that city
has none. Shards of older formats lack it: it reads as None.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pyarrow as pa

from mapdata.cache.arrow import column_array
from mapdata.types import MapSample

FORMAT_3_FIELDS: tuple[tuple[str, pa.DataType], ...] = (("nearest_train_m", pa.float64()),)
FORMAT_3_COLUMNS = tuple(name for name, _ in FORMAT_3_FIELDS)


def check_format3(sample: MapSample) -> str | None:
    """The problem with the sample's format-3 fields, or None."""
    value = sample.nearest_train_m
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"nearest_train_m must be a float or None, got {type(value).__name__}"
    if math.isnan(value) or value < 0:
        return f"nearest_train_m must be >= 0 (or +inf), got {value}"
    return None


def format3_arrays(samples: Sequence[MapSample]) -> dict[str, pa.Array]:
    """The format-3 columns of these samples."""
    values = [None if s.nearest_train_m is None else float(s.nearest_train_m) for s in samples]
    return {"nearest_train_m": pa.array(values, pa.float64())}


def format3_values(table: pa.Table, num_rows: int) -> list[float | None]:
    """`nearest_train_m` per row (None where null or where the table lacks the column)."""
    if "nearest_train_m" not in table.column_names:
        return [None] * num_rows
    return column_array(table, "nearest_train_m").to_pylist()
