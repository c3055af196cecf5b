"""The predictions file: round trip in the DESIGN schema, and validation errors on read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from mapdata.errors import InputError
from mapdata.eval.predictions import (
    PREDICTIONS_SCHEMA,
    predictions_dims,
    predictions_schema,
    read_predictions,
    write_predictions,
)


def sample_predictions() -> dict:
    return {
        "b-token": (
            np.array([0, 2]),
            np.array([0.9, 0.25]),
            [np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 1.0]]), np.array([[5.0, -1.0], [6.0, -1.0]])],
        ),
        "a-token": (np.zeros(0, np.int64), np.zeros(0), []),
        "c-token": (np.array([1]), np.array([0.5]), [np.array([[1.0, 1.0], [2.0, 2.0]])]),
    }


def test_round_trip_keeps_order_values_and_schema(tmp_path: Path) -> None:
    path = tmp_path / "pred.parquet"
    original = sample_predictions()
    write_predictions(path, original)
    assert pq.read_schema(path).remove_metadata().equals(PREDICTIONS_SCHEMA)
    loaded = read_predictions(path)
    assert list(loaded) == list(original)
    for sample_id, (classes, scores, lines) in original.items():
        got_classes, got_scores, got_lines = loaded[sample_id]
        np.testing.assert_array_equal(got_classes, classes)
        np.testing.assert_allclose(got_scores, np.asarray(scores, np.float32))
        assert len(got_lines) == len(lines)
        for got, want in zip(got_lines, lines, strict=True):
            np.testing.assert_array_equal(got, want.astype(np.float32))
    assert not (tmp_path / "pred.parquet.partial").exists()


def test_writes_are_deterministic(tmp_path: Path) -> None:
    write_predictions(tmp_path / "one.parquet", sample_predictions())
    write_predictions(tmp_path / "two.parquet", sample_predictions())
    assert (tmp_path / "one.parquet").read_bytes() == (tmp_path / "two.parquet").read_bytes()


def write_raw(path: Path, rows: list[dict], schema: pa.Schema = PREDICTIONS_SCHEMA) -> Path:
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), path)
    return path


GOOD_LINE = [[0.0, 0.0], [1.0, 0.0]]


@pytest.mark.parametrize(
    ("row", "problem"),
    [
        ({"pred_class": [0], "pred_score": [0.5], "pred_polyline": [[[0.0, 0.0]]]}, "1 point"),
        ({"pred_class": [0, 1], "pred_score": [0.5], "pred_polyline": [GOOD_LINE]}, "2 classes"),
        ({"pred_class": [7], "pred_score": [0.5], "pred_polyline": [GOOD_LINE]}, "class id 7"),
        ({"pred_class": [0], "pred_score": [float("nan")], "pred_polyline": [GOOD_LINE]}, "score"),
        (
            {
                "pred_class": [0],
                "pred_score": [0.5],
                "pred_polyline": [[[0.0, 0.0], [1.0, float("inf")]]],
            },
            "non-finite",
        ),
        ({"pred_class": None, "pred_score": [0.5], "pred_polyline": [GOOD_LINE]}, "is null"),
    ],
)
def test_bad_rows_name_file_sample_and_problem(tmp_path: Path, row: dict, problem: str) -> None:
    good = {"sample_id": "ok", "pred_class": [0], "pred_score": [0.1], "pred_polyline": [GOOD_LINE]}
    path = write_raw(tmp_path / "bad.parquet", [good, {"sample_id": "bad-sample", **row}])
    with pytest.raises(InputError, match=problem) as error:
        read_predictions(path)
    assert error.value.record == "bad-sample"
    assert error.value.path == str(path)


def test_duplicate_sample_ids_and_missing_columns_are_errors(tmp_path: Path) -> None:
    row = {
        "sample_id": "twice",
        "pred_class": [0],
        "pred_score": [0.1],
        "pred_polyline": [GOOD_LINE],
    }
    path = write_raw(tmp_path / "dup.parquet", [row, row])
    with pytest.raises(InputError, match="more than one row") as error:
        read_predictions(path)
    assert error.value.record == "twice"
    partial = pa.schema(
        [PREDICTIONS_SCHEMA.field("sample_id"), PREDICTIONS_SCHEMA.field("pred_class")]
    )
    path = write_raw(tmp_path / "cols.parquet", [{"sample_id": "x", "pred_class": [0]}], partial)
    with pytest.raises(InputError, match="missing column"):
        read_predictions(path)
    (tmp_path / "junk.parquet").write_text("not parquet")
    with pytest.raises(InputError, match="cannot read"):
        read_predictions(tmp_path / "junk.parquet")


def test_wrong_column_types_and_null_coordinates_are_errors(tmp_path: Path) -> None:
    good = {"sample_id": "s", "pred_class": [0], "pred_score": [0.5], "pred_polyline": [GOOD_LINE]}
    # Classes as strings, polylines without the fixed-size point type, ids as integers.
    for field, data_type, value, problem in [
        ("pred_class", pa.list_(pa.string()), ["0"], "list of numbers"),
        (
            "pred_polyline",
            pa.list_(pa.list_(pa.list_(pa.float32()))),
            [GOOD_LINE],
            "fixed_size_list",
        ),
        ("sample_id", pa.int64(), 3, "must be string"),
    ]:
        schema = PREDICTIONS_SCHEMA.set(
            PREDICTIONS_SCHEMA.get_field_index(field), pa.field(field, data_type)
        )
        path = write_raw(tmp_path / f"{field}.parquet", [{**good, field: value}], schema)
        with pytest.raises(InputError, match=problem):
            read_predictions(path)
    nulls = {**good, "sample_id": "holey", "pred_polyline": [[[0.0, 0.0], [1.0, None]]]}
    path = write_raw(tmp_path / "nulls.parquet", [good | {"sample_id": "fine"}, nulls])
    with pytest.raises(InputError, match="null coordinates") as error:
        read_predictions(path)
    assert error.value.record == "holey"


def test_empty_file_reads_as_no_predictions(tmp_path: Path) -> None:
    write_predictions(tmp_path / "empty.parquet", {})
    assert read_predictions(tmp_path / "empty.parquet") == {}


def test_writer_refuses_class_ids_outside_the_classes(tmp_path: Path) -> None:
    bad = {"s": (np.array([256]), np.array([0.5]), [np.array(GOOD_LINE)])}
    with pytest.raises(ValueError, match="class ids"):
        write_predictions(tmp_path / "p.parquet", bad)
    assert not (tmp_path / "p.parquet").exists()


def test_3d_round_trip_and_dims_from_the_schema(tmp_path: Path) -> None:
    """The contract's 3D form: [3] points written with dims=3, read back [L, 3]; the 2D
    writer keeps x, y of the same input."""
    lifted = {
        sid: (c, s, [np.column_stack([line, np.arange(len(line)) * 0.25]) for line in lines])
        for sid, (c, s, lines) in sample_predictions().items()
    }
    three, two = tmp_path / "three.parquet", tmp_path / "two.parquet"
    write_predictions(three, lifted, dims=3)
    write_predictions(two, lifted)
    assert pq.read_schema(three).remove_metadata().equals(predictions_schema(3))
    assert (predictions_dims(three), predictions_dims(two)) == (3, 2)
    for path, dims in ((three, 3), (two, 2)):
        loaded = read_predictions(path)
        for sample_id, (_, _, lines) in lifted.items():
            for got, want in zip(loaded[sample_id][2], lines, strict=True):
                np.testing.assert_array_equal(got, want[:, :dims].astype(np.float32))
    flat = {"s": (np.array([0]), np.array([0.5]), [np.zeros((2, 2))])}
    with pytest.raises(ValueError, match=r"want \[K, 3\]"):
        write_predictions(tmp_path / "x.parquet", flat, dims=3)


def test_other_point_sizes_are_refused(tmp_path: Path) -> None:
    four = write_raw(
        tmp_path / "four.parquet",
        [
            {
                "sample_id": "s",
                "pred_class": [0],
                "pred_score": [0.5],
                "pred_polyline": [[[0.0] * 4] * 2],
            }
        ],
        predictions_schema(2).set(
            3, pa.field("pred_polyline", pa.list_(pa.list_(pa.list_(pa.float32(), 4))))
        ),
    )
    for read in (read_predictions, predictions_dims):
        with pytest.raises(InputError, match=r"fixed_size_list<float32>\[2 or 3\]"):
            read(four)


@pytest.mark.parametrize("where", ["score", "point"])
def test_writer_refuses_values_that_overflow_float32(tmp_path: Path, where: str) -> None:
    """1e39 is finite in float64 but inf in the file's float32: never written."""
    score, line = np.array([0.5]), np.array([[0.0, 0.0], [1.0, 0.0]])
    if where == "score":
        score = np.array([1e39])
    else:
        line = np.array([[0.0, 0.0], [1e39, 0.0]])
    path = tmp_path / "huge.parquet"
    with pytest.raises(ValueError, match="not finite in float32"):
        write_predictions(path, {"s": (np.array([0]), score, [line])})
    assert not path.exists()
