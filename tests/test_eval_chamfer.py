"""Resampling, Chamfer distance and the pruning bounds of `mapdata.eval` (properties + examples)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mapdata.eval import chamfer
from mapdata.eval.resample import resample_polylines
from tests.reference.eval import reference_chamfer, reference_resample

coordinate = st.floats(-40.0, 40.0, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def polylines(draw: st.DrawFn, max_vertices: int = 8) -> np.ndarray:
    count = draw(st.integers(2, max_vertices))
    return draw(arrays(np.float64, (count, 2), elements=coordinate))


def xy(lines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    points = resample_polylines(lines)
    return np.ascontiguousarray(points[..., 0]), np.ascontiguousarray(points[..., 1])


def test_resample_by_hand() -> None:
    points = resample_polylines([np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]])], 7)[0]
    expected = [[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2], [3, 3]]
    np.testing.assert_allclose(points, expected, atol=1e-12)
    # Repeated vertices are stepped over; a zero-length line repeats its point.
    repeated = resample_polylines([np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0]])], 3)[0]
    np.testing.assert_allclose(repeated, [[0, 0], [1, 0], [2, 0]], atol=1e-12)
    still = resample_polylines([np.array([[1.0, 2.0], [1.0, 2.0]])], 4)[0]
    np.testing.assert_array_equal(still, [[1.0, 2.0]] * 4)
    # A subnormal length whose spacing underflows to 0 (found by hypothesis) is a point too.
    tiny = resample_polylines([np.array([[5e-324, 0.0], [0.0, 0.0]])], 100)[0]
    assert np.isfinite(tiny).all() and tiny.shape == (100, 2)
    assert tiny[0, 0] == 5e-324 and tiny[-1, 0] == 0.0


@settings(max_examples=150, deadline=None)
@given(st.lists(polylines(), min_size=1, max_size=6))
def test_resample_matches_shapely_interpolate(lines: list[np.ndarray]) -> None:
    fast = resample_polylines(lines)
    assert fast.shape == (len(lines), 100, 2)
    for line, points in zip(lines, fast, strict=True):
        np.testing.assert_allclose(points, reference_resample(line), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(points[[0, -1]], line[[0, -1]])


def test_resample_of_a_line_does_not_depend_on_its_batch() -> None:
    rng = np.random.default_rng(3)
    lines = [np.cumsum(rng.normal(0, 5, (12, 2)), axis=0) for _ in range(50)]
    alone = resample_polylines(lines[-1:])[0]
    np.testing.assert_allclose(resample_polylines(lines)[-1], alone, rtol=0, atol=1e-12)


def test_chamfer_by_hand() -> None:
    # Parallel lines 0.7 m apart: every point's nearest neighbour is straight across.
    ax, ay = xy([np.array([[0.0, 0.0], [10.0, 0.0]])])
    bx, by = xy([np.array([[0.0, 0.7], [10.0, 0.7]])])
    assert chamfer.chamfer_exact(ax, ay, bx, by)[0] == pytest.approx(0.7, abs=1e-12)
    # Two points vs three on a line: mins a->b 0, 0; b->a 0, 0, 3 -> 1/2 (0 + 1) = 0.5.
    a = (np.array([[0.0, 1.0]]), np.array([[0.0, 0.0]]))
    b = (np.array([[0.0, 1.0, 4.0]]), np.array([[0.0, 0.0, 0.0]]))
    assert chamfer.chamfer_exact(*a, *b)[0] == pytest.approx(0.5)


@settings(max_examples=100, deadline=None)
@given(st.lists(polylines(), min_size=2, max_size=6), st.data())
def test_fast_and_exact_agree_within_the_bound_and_bounds_are_below(
    lines: list[np.ndarray], data: st.DataObject
) -> None:
    x, y = xy(lines)
    count = len(lines)
    index_a = np.array(data.draw(st.lists(st.integers(0, count - 1), min_size=1, max_size=8)))
    index_b = np.array(
        data.draw(st.lists(st.integers(0, count - 1), min_size=len(index_a), max_size=len(index_a)))
    )
    exact = chamfer.chamfer_exact(x[index_a], y[index_a], x[index_b], y[index_b])
    for k, (i, j) in enumerate(zip(index_a, index_b, strict=True)):
        reference = reference_chamfer(np.stack([x[i], y[i]], 1), np.stack([x[j], y[j]], 1))
        assert exact[k] == pytest.approx(reference, rel=0, abs=1e-12)
    fast, bound = chamfer.chamfer_fast(x, y, x, y, index_a, index_b)
    assert np.all(np.abs(fast - exact) <= bound)
    chunks = chamfer.chunk_boxes(x, y)
    gap = chamfer.box_gap(chamfer.line_boxes(chunks)[index_a], chamfer.line_boxes(chunks)[index_b])
    lower = chamfer.chunk_box_bound(chunks[index_a], chunks[index_b])
    assert np.all(gap <= exact + 1e-12)
    assert np.all(lower <= exact + 1e-12)
    assert np.all(gap <= lower + 1e-12)  # the chunk bound is the tighter one


def test_chunk_bound_is_tight_for_far_parallel_lines() -> None:
    x, y = xy([np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([[0.0, 3.0], [20.0, 3.0]])])
    chunks = chamfer.chunk_boxes(x, y)
    assert chamfer.chunk_box_bound(chunks[:1], chunks[1:])[0] == pytest.approx(3.0)


def test_a_length_that_underflows_keeps_the_line_s_own_ends() -> None:
    # dx = 8.6e-276 squares to 0: the length is 0, yet the last point is the last vertex
    # (found by hypothesis after the 3D resampling came in).
    line = np.array([[8.624975656237148e-276, 0.0], [0.0, 0.0]])
    points = resample_polylines([line])[0]
    np.testing.assert_array_equal(points[[0, -1]], line[[0, -1]])
