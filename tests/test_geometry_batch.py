"""The batched geometry steps against their per-item definitions (properties and examples)."""

from __future__ import annotations

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.geometry import line_parts, roi_box
from mapdata.geometry_batch import (
    ROI_MARGIN,
    boxes_touch,
    cut_merge_explode,
    groups,
    move,
    pairs_within,
    transform_points_se3,
)
from tests.strategies import polylines

ROI = (-30.0, -15.0, 30.0, 15.0)


def _one_by_one(lines: list[shapely.LineString], box: shapely.Polygon) -> list[list[np.ndarray]]:
    """The outline rule's cut step written per line: intersect, line-merge, explode."""
    out = []
    for line in lines:
        cut = line.intersection(box)
        if isinstance(cut, shapely.MultiLineString):
            cut = shapely.line_merge(cut)
        out.append(line_parts(cut))
    return out


@settings(max_examples=200, deadline=None)
@given(st.lists(polylines(max_vertices=12), min_size=1, max_size=6), st.booleans())
def test_cut_merge_explode_equals_the_per_line_rule(lines: list, grow: bool) -> None:
    geoms = [shapely.LineString(coords) for coords in lines]
    box = roi_box(ROI, ROI_MARGIN if grow else -ROI_MARGIN)
    parts, owner = cut_merge_explode(np.array(geoms, dtype=object), box)
    expected = _one_by_one(geoms, box)
    assert [int(o) for o in owner] == [i for i, p in enumerate(expected) for _ in p]
    flat = [coords for per_line in expected for coords in per_line]
    assert len(parts) == len(flat)
    for part, coords in zip(parts, flat, strict=True):
        np.testing.assert_array_equal(shapely.get_coordinates(part), coords)


@given(st.lists(st.integers(0, 5), max_size=30))
def test_groups_and_pairs_within_match_brute_force(owners: list[int]) -> None:
    owner = np.sort(np.array(owners, dtype=np.int64))
    for k, rows in enumerate(groups(owner, 6)):
        assert (owner[rows] == k).all() and rows.stop - rows.start == owners.count(k)
    i, j = pairs_within(owner)
    expected = [(a, b) for a in range(len(owner)) for b in range(a + 1, len(owner))]
    expected = [(a, b) for a, b in expected if owner[a] == owner[b]]
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == expected


def test_move_applies_each_frames_own_transform() -> None:
    rng = np.random.default_rng(0)
    coords = rng.normal(size=(7, 3))
    frame_of = np.array([0, 0, 0, 2, 2, 2, 2])  # frame 1 has no vertex
    transforms = np.stack([np.eye(4)] * 3)
    transforms[:, :3, 3] = [[1.0, 0, 0], [0, 5.0, 0], [0, 0, -2.0]]
    moved = move(coords, frame_of, transforms)
    np.testing.assert_array_equal(moved[:3], transform_points_se3(coords[:3], transforms[0]))
    np.testing.assert_array_equal(moved[3:], transform_points_se3(coords[3:], transforms[2]))


def test_boxes_touch_counts_touching_edges() -> None:
    bounds = np.array([[0.0, 0, 1, 1], [1.0, 0, 2, 1], [3.0, 3, 4, 4]])
    i, j = np.array([0, 0, 1]), np.array([1, 2, 2])
    assert boxes_touch(bounds, i, j).tolist() == [True, False, False]
