"""Reading nested polyline columns (list<list<fixed_size_list<float32>[D]>>) into flat arrays.

Shared by the predictions reader and the GT loader: one pass over the Arrow buffers, no
per-row Python work, and errors that name the file, the sample and the problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from mapdata.errors import InputError


@dataclass(frozen=True)
class NestedLines:
    """Rows of lines: row r holds lines line_start[r] : line_start[r + 1]; line i holds
    vertices vertex_start[i] : vertex_start[i + 1] of `vertices` [T, D] float64."""

    line_start: np.ndarray
    vertex_start: np.ndarray
    vertices: np.ndarray

    def row_counts(self) -> np.ndarray:
        return np.diff(self.line_start)

    def split_rows(self, dims: int = 2) -> list[list[np.ndarray]]:
        """Per row, its lines as [K, dims] arrays (views into `vertices`)."""
        lines = np.split(self.vertices[:, :dims], self.vertex_start[1:-1])
        return [lines[a:b] for a, b in zip(self.line_start[:-1], self.line_start[1:], strict=True)]


def first_duplicate(sample_ids: list[str]) -> str | None:
    """The first sample id that appears a second time, or None."""
    seen: set[str] = set()
    for sample_id in sample_ids:
        if sample_id in seen:
            return sample_id
        seen.add(sample_id)
    return None


def _combined(table: pa.Table, name: str) -> pa.Array:
    return table[name].combine_chunks()


def _is_list(data_type: pa.DataType) -> bool:
    return pa.types.is_list(data_type) or pa.types.is_large_list(data_type)


def _is_number(data_type: pa.DataType) -> bool:
    return pa.types.is_integer(data_type) or pa.types.is_floating(data_type)


def string_column(table: pa.Table, name: str, path: str) -> list[str]:
    """A non-null string column as Python strings."""
    array = _combined(table, name)
    if not (pa.types.is_string(array.type) or pa.types.is_large_string(array.type)):
        raise InputError(path, None, f"column {name!r} must be string, got {array.type}")
    if array.null_count:
        row = int(np.flatnonzero(np.asarray(array.is_null()))[0])
        raise InputError(path, None, f"column {name!r} is null in row {row}")
    return array.to_pylist()


def list_column(
    table: pa.Table, name: str, value_type: pa.DataType, path: str, sample_ids: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """A list<number> column as (row starts [R + 1], values cast to value_type): no nulls."""
    array = _combined(table, name)
    if not (_is_list(array.type) and _is_number(array.type.value_type)):
        raise InputError(path, None, f"column {name!r} must be a list of numbers, got {array.type}")
    _no_nulls(array, name, path, sample_ids)
    values = array.values
    if values.null_count:
        _raise_null_value(array, name, path, sample_ids)
    offsets = np.asarray(array.offsets, np.int64)
    flat = values.slice(offsets[0], offsets[-1] - offsets[0])
    try:
        flat = flat.cast(value_type)
    except pa.ArrowInvalid as error:
        raise InputError(path, None, f"column {name!r}: {error}") from error
    return offsets - offsets[0], flat.to_numpy(zero_copy_only=False)


def nested_lines_column(
    table: pa.Table, name: str, dims: int | tuple[int, ...], path: str, sample_ids: list[str]
) -> NestedLines:
    """A list<list<fixed_size_list<number>[D]>> column as `NestedLines` (float64 [T, D]), D
    being `dims` or one of the `dims` given as a tuple."""
    allowed = (dims,) if isinstance(dims, int) else tuple(dims)
    rows = _combined(table, name)
    row_type = rows.type
    if not (
        _is_list(row_type)
        and _is_list(row_type.value_type)
        and pa.types.is_fixed_size_list(row_type.value_type.value_type)
        and row_type.value_type.value_type.list_size in allowed
        and _is_number(row_type.value_type.value_type.value_type)
    ):
        sizes = " or ".join(map(str, allowed))
        raise InputError(
            path,
            None,
            f"column {name!r} must be list<list<fixed_size_list<float32>[{sizes}]>>, "
            f"got {row_type}",
        )
    width = row_type.value_type.value_type.list_size
    _no_nulls(rows, name, path, sample_ids)
    row_offsets = np.asarray(rows.offsets, np.int64)
    lines = rows.values.slice(row_offsets[0], row_offsets[-1] - row_offsets[0])
    if lines.null_count:
        _raise_null_value(rows, name, path, sample_ids)
    line_offsets = np.asarray(lines.offsets, np.int64)
    points = lines.values.slice(line_offsets[0], line_offsets[-1] - line_offsets[0])
    vertex_start = line_offsets - line_offsets[0]
    line_start = row_offsets - row_offsets[0]
    if points.null_count or points.values.null_count:
        null_point = np.asarray(points.is_null()) | np.asarray(points.flatten().is_null()).reshape(
            -1, width
        ).any(axis=1)
        line = np.searchsorted(vertex_start, np.flatnonzero(null_point)[0], side="right") - 1
        row = int(np.searchsorted(line_start, line, side="right") - 1)
        raise InputError(path, sample_ids[row], f"column {name!r}: null coordinates")
    coordinates = points.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
    return NestedLines(line_start, vertex_start, coordinates.reshape(-1, width))


def _no_nulls(array: pa.Array, name: str, path: str, sample_ids: list[str]) -> None:
    if array.null_count:
        row = int(np.flatnonzero(np.asarray(array.is_null()))[0])
        raise InputError(path, sample_ids[row], f"column {name!r} is null")


def _raise_null_value(rows: pa.Array, name: str, path: str, sample_ids: list[str]) -> None:
    for row, value in enumerate(rows.to_pylist()):
        if any(item is None for item in value):
            raise InputError(path, sample_ids[row], f"column {name!r} holds a null entry")
    raise InputError(path, None, f"column {name!r} holds a null entry")
