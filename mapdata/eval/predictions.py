"""The predictions file (docs/design.md, "Predictions file"): write and validated read.

Parquet, one row per sample: sample_id string; pred_class list<int8>; pred_score
list<float32>; pred_polyline list<list<fixed_size_list<float32>[D]>> with D = 2 (x, y) or
D = 3 (x, y, z), in the cache's GT frame, metres, each polyline >= 2 points. The trainer writes
2D files, `import_maptr_results` 3D ones where the results have z; the evaluator reads both.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mapdata.errors import InputError
from mapdata.eval.columns import (
    NestedLines,
    first_duplicate,
    list_column,
    nested_lines_column,
    string_column,
)
from mapdata.eval.evaluator import PredFrame
from mapdata.types import ALL_CLASS_NAMES

POLYLINE_DIMS = (2, 3)


def predictions_schema(dims: int = 2) -> pa.Schema:
    """The schema of a predictions file whose points have `dims` (2 or 3) coordinates."""
    if dims not in POLYLINE_DIMS:
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    return pa.schema(
        [
            pa.field("sample_id", pa.string(), nullable=False),
            pa.field("pred_class", pa.list_(pa.int8())),
            pa.field("pred_score", pa.list_(pa.float32())),
            pa.field("pred_polyline", pa.list_(pa.list_(pa.list_(pa.float32(), dims)))),
        ]
    )


PREDICTIONS_SCHEMA = predictions_schema(2)


def write_predictions(
    path: str | Path, predictions: Mapping[str, PredFrame], *, dims: int = 2
) -> None:
    """Write one row per sample, in the mapping's order, atomically (temp name, then rename).

    Points keep their first `dims` coordinates (2: x, y; 3: x, y, z, so every polyline then
    needs 3 columns). ValueError for what the reader would refuse, e.g. a value that is not
    finite in float32 (1e39 overflows to inf).
    """
    schema = predictions_schema(dims)
    sample_ids = list(predictions)
    classes, scores, counts, vertices, per_row = [], [], [], [], []
    for sample_id in sample_ids:
        pred_class, pred_score, polylines = predictions[sample_id]
        if not len(pred_class) == len(pred_score) == len(polylines):
            raise ValueError(
                f"sample {sample_id!r}: {len(pred_class)} classes, {len(pred_score)} scores, "
                f"{len(polylines)} polylines"
            )
        class_id = np.asarray(pred_class)
        if class_id.size and (
            not np.issubdtype(class_id.dtype, np.integer)
            or class_id.min() < 0
            or class_id.max() >= len(ALL_CLASS_NAMES)
        ):
            raise ValueError(
                f"sample {sample_id!r}: class ids must be 0..{len(ALL_CLASS_NAMES) - 1}"
            )
        with np.errstate(over="ignore"):
            score = np.asarray(pred_score, np.float32)
        if not np.isfinite(score).all():
            raise ValueError(f"sample {sample_id!r}: a score is not finite in float32")
        classes.append(class_id.astype(np.int8))
        scores.append(score)
        per_row.append(len(polylines))
        for line in polylines:
            with np.errstate(over="ignore"):
                line = np.asarray(line, np.float32)
            if line.ndim != 2 or line.shape[1] < dims:
                raise ValueError(
                    f"sample {sample_id!r}: polyline of shape {line.shape}, want [K, {dims}]"
                )
            if not np.isfinite(line[:, :dims]).all():
                raise ValueError(f"sample {sample_id!r}: a polyline is not finite in float32")
            counts.append(len(line))
            vertices.append(line[:, :dims])
    row_offsets = _offsets(per_row)
    points = pa.FixedSizeListArray.from_arrays(
        pa.array(np.concatenate([np.zeros((0, dims), np.float32), *vertices]).ravel()), dims
    )
    lines = pa.ListArray.from_arrays(pa.array(_offsets(counts)), points)
    table = pa.table(
        {
            "sample_id": pa.array(sample_ids, pa.string()),
            "pred_class": pa.ListArray.from_arrays(
                pa.array(row_offsets), pa.array(np.concatenate([np.zeros(0, np.int8), *classes]))
            ),
            "pred_score": pa.ListArray.from_arrays(
                pa.array(row_offsets),
                pa.array(np.concatenate([np.zeros(0, np.float32), *scores])),
            ),
            "pred_polyline": pa.ListArray.from_arrays(pa.array(row_offsets), lines),
        },
        schema=schema,
    )
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    pq.write_table(table, partial)
    os.replace(partial, path)


def _offsets(counts: list[int]) -> np.ndarray:
    return np.concatenate(([0], np.cumsum(counts, dtype=np.int64))).astype(np.int32)


def predictions_dims(path: str | Path) -> int:
    """2 or 3: the coordinates per point of a predictions file, from its schema alone (cheap,
    before any data is read); InputError for an unreadable file or another point type."""
    path = str(path)
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowInvalid) as error:
        raise InputError(path, None, f"cannot read predictions Parquet: {error}") from error
    point = _point_type(schema)
    if point is None or point.list_size not in POLYLINE_DIMS:
        found = schema.field("pred_polyline").type if "pred_polyline" in schema.names else None
        raise InputError(
            path,
            None,
            "column 'pred_polyline' must be list<list<fixed_size_list<float32>[2 or 3]>>, "
            f"got {found}",
        )
    return point.list_size


def _point_type(schema: pa.Schema) -> pa.FixedSizeListType | None:
    if "pred_polyline" not in schema.names:
        return None
    data_type = schema.field("pred_polyline").type
    for _ in range(2):
        if not (pa.types.is_list(data_type) or pa.types.is_large_list(data_type)):
            return None
        data_type = data_type.value_type
    return data_type if pa.types.is_fixed_size_list(data_type) else None


def read_predictions(path: str | Path) -> dict[str, PredFrame]:
    """Read and validate a predictions file: {sample_id: (classes, scores, polylines)}, the
    polylines [L, D] with the file's D (2 or 3, `predictions_dims`).

    InputError names the file, the sample and the problem: missing column, null, duplicate
    sample id, lengths that disagree, a polyline with < 2 points, a non-finite value, an
    unknown class id.
    """
    path = str(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as error:
        raise InputError(path, None, f"cannot read predictions Parquet: {error}") from error
    missing = [name for name in PREDICTIONS_SCHEMA.names if name not in table.column_names]
    if missing:
        raise InputError(
            path, None, f"missing column(s) {missing}; want {PREDICTIONS_SCHEMA.names}"
        )
    sample_ids = string_column(table, "sample_id", path)
    duplicate = first_duplicate(sample_ids)
    if duplicate is not None:
        raise InputError(path, duplicate, "sample id appears in more than one row")

    class_start, class_id = list_column(table, "pred_class", pa.int64(), path, sample_ids)
    score_start, score = list_column(table, "pred_score", pa.float64(), path, sample_ids)
    lines = nested_lines_column(table, "pred_polyline", POLYLINE_DIMS, path, sample_ids)
    num_class, num_score, num_lines = np.diff(class_start), np.diff(score_start), lines.row_counts()
    bad = np.flatnonzero((num_class != num_score) | (num_class != num_lines))
    if len(bad):
        row = int(bad[0])
        raise InputError(
            path,
            sample_ids[row],
            f"{num_class[row]} classes, {num_score[row]} scores, {num_lines[row]} polylines",
        )
    _check_values(path, sample_ids, class_start, class_id, score, lines)

    classes = np.split(class_id, class_start[1:-1])
    scores = np.split(score, score_start[1:-1])
    polylines = lines.split_rows(lines.vertices.shape[1])
    return {
        sample_id: (classes[row], scores[row], polylines[row])
        for row, sample_id in enumerate(sample_ids)
    }


def _check_values(
    path: str,
    sample_ids: list[str],
    class_start: np.ndarray,
    class_id: np.ndarray,
    score: np.ndarray,
    lines: NestedLines,
) -> None:
    """Class ids in range, finite scores, >= 2 finite points per polyline."""

    def row_of(position: int, starts: np.ndarray) -> tuple[str, int]:
        row = int(np.searchsorted(starts, position, side="right") - 1)
        return sample_ids[row], position - int(starts[row])

    bad_class = np.flatnonzero((class_id < 0) | (class_id >= len(ALL_CLASS_NAMES)))
    if len(bad_class):
        sample_id, index = row_of(int(bad_class[0]), class_start)
        raise InputError(
            path,
            sample_id,
            f"prediction {index}: class id {class_id[bad_class[0]]} is not one "
            f"of 0..{len(ALL_CLASS_NAMES) - 1} {ALL_CLASS_NAMES}",
        )
    bad_score = np.flatnonzero(~np.isfinite(score))
    if len(bad_score):
        sample_id, index = row_of(int(bad_score[0]), class_start)
        raise InputError(
            path, sample_id, f"prediction {index}: score {score[bad_score[0]]} is not finite"
        )
    points_per_line = np.diff(lines.vertex_start)
    short = np.flatnonzero(points_per_line < 2)
    if len(short):
        sample_id, index = row_of(int(short[0]), lines.line_start)
        raise InputError(
            path,
            sample_id,
            f"prediction {index}: polyline has {points_per_line[short[0]]} point(s), needs >= 2",
        )
    finite = np.isfinite(lines.vertices).all(axis=1)
    if not finite.all():
        line = int(
            np.searchsorted(lines.vertex_start, np.flatnonzero(~finite)[0], side="right") - 1
        )
        sample_id, index = row_of(line, lines.line_start)
        raise InputError(
            path, sample_id, f"prediction {index}: polyline has non-finite coordinates"
        )
