"""Small Arrow <-> numpy helpers shared by the cache's column codecs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa


def offsets_array(counts: Sequence[int] | np.ndarray) -> pa.Array:
    offsets = np.zeros(len(counts) + 1, dtype=np.int32)
    np.cumsum(counts, out=offsets[1:])
    return pa.array(offsets)


def fixed_list(values: np.ndarray, size: int, value_type: pa.DataType) -> pa.FixedSizeListArray:
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), type=value_type), size)


def column_array(table: pa.Table, name: str) -> pa.Array:
    """One column as a single Arrow array (chunks combined only when there are several)."""
    column = table.column(name)
    return column.combine_chunks() if column.num_chunks != 1 else column.chunk(0)


def list_offsets(array: pa.ListArray) -> np.ndarray:
    """Offsets (int64) of a (possibly sliced) list array, relative to `array.flatten()`."""
    offsets = np.asarray(array.offsets, dtype=np.int64)
    return offsets - offsets[0]


def fixed_values(array: pa.FixedSizeListArray, shape: tuple[int, ...]) -> np.ndarray:
    return array.flatten().to_numpy(zero_copy_only=False).reshape(shape)
