"""AV2 divider selection and chaining, and the crossings' long axis: examples and properties."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.converters.av2.crossings import long_axis
from mapdata.converters.av2.dividers import (
    BoundaryEntry,
    SegmentLinks,
    chain_boundaries,
    divider_entries,
    divider_paths,
)
from tests.reference.av2 import long_axis as reference_long_axis
from tests.reference.av2 import reference_paths


def line(*xy: tuple[float, float]) -> np.ndarray:
    return np.array([(x, y, 0.0) for x, y in xy])


def segment(sid: int, y_right: float, x0: float, x1: float, **links: object) -> SegmentLinks:
    """A lane segment along x between y_right and y_right + 3."""
    return SegmentLinks(
        id=sid,
        left=line((x0, y_right + 3), (x1, y_right + 3)),
        right=line((x0, y_right), (x1, y_right)),
        left_neighbor_id=links.get("left"),  # type: ignore[arg-type]
        right_neighbor_id=links.get("right"),  # type: ignore[arg-type]
        predecessors=tuple(links.get("pred", ())),  # type: ignore[arg-type]
        successors=tuple(links.get("succ", ())),  # type: ignore[arg-type]
    )


def test_three_lanes_give_each_shared_line_once() -> None:
    # A (right-most), B, C (left-most): the lines A|B and B|C, each once.
    a = segment(1, 0, 0, 10, left=2)
    b = segment(2, 3, 0, 10, left=3, right=1)
    c = segment(3, 6, 0, 10, right=2)
    left, right = divider_entries([a, b, c])
    assert list(left) == [1, 2]  # A's left (= B's right) and B's left (= C's right)
    assert list(right) == []  # B's and C's right entries were dropped as duplicates
    paths = divider_paths([a, b, c])
    assert [p[:, 1].tolist() for p in paths] == [[3.0, 3.0], [6.0, 6.0]]


def test_right_entry_survives_when_its_neighbour_has_no_left_entry() -> None:
    # B's right neighbour A has no left neighbour recorded: B's right is kept, A has no entry.
    a = segment(1, 0, 0, 10)
    b = segment(2, 3, 0, 10, right=1)
    left, right = divider_entries([a, b])
    assert list(left) == [] and list(right) == [2]


def test_a_left_entry_is_dropped_when_it_is_the_right_neighbour_of_a_kept_right_entry() -> None:
    # X keeps its right entry (its neighbour Y is not X's left); Y's left entry is then dropped.
    x = segment(1, 3, 0, 10, right=2)
    y = segment(2, 0, 0, 10, left=9)  # left neighbour 9 is outside the selection
    left, right = divider_entries([x, y])
    assert list(right) == [1] and list(left) == []


def test_consecutive_segments_chain_into_one_line() -> None:
    first = segment(1, 0, 0, 10, left=5, succ=[2])
    second = segment(2, 0, 10, 25, left=6, pred=[1])
    left, _ = divider_entries([first, second])
    (path,) = chain_boundaries(left)
    assert path[:, 0].tolist() == [0.0, 10.0, 25.0]


def test_a_fork_gives_one_path_per_branch_in_insertion_order() -> None:
    trunk = segment(1, 0, 0, 10, left=7, succ=[2, 3])
    straight = SegmentLinks(2, line((10, 3), (20, 3)), line((10, 0), (20, 0)), 8, None, (1,), ())
    bend = SegmentLinks(3, line((10, 3), (18, 9)), line((10, 0), (18, 6)), 9, None, (1,), ())
    left, _ = divider_entries([trunk, straight, bend])
    paths = chain_boundaries(left)
    assert [p[-1, :2].tolist() for p in paths] == [[20.0, 3.0], [18.0, 9.0]]


def test_vertices_are_joined_at_one_millimetre() -> None:
    first = segment(1, 0, 0, 10, left=5, succ=[2])
    second = SegmentLinks(
        2, line((10.0004, 3.0002), (20, 3)), line((10, 0), (20, 0)), 6, None, (1,), ()
    )
    (path,) = chain_boundaries(divider_entries([first, second])[0])
    assert len(path) == 3  # the 0.4 mm gap rounds away: no extra edge, one line


# A small integer grid makes shared vertices, forks, merges and cycles likely.
grid_point = st.tuples(st.integers(0, 3), st.integers(0, 3))


@st.composite
def boundary_sets(draw: st.DrawFn) -> dict[int, dict]:
    count = draw(st.integers(1, 6))
    ids = list(range(100, 100 + count))
    entries = {}
    for sid in ids:
        pts = draw(st.lists(grid_point, min_size=2, max_size=4))
        links = st.lists(st.sampled_from([*ids, 999]), max_size=2, unique=True)
        entries[sid] = {
            "polyline": np.array([(x, y, 0.5) for x, y in pts], float),
            "predecessors": draw(links),
            "successors": draw(links),
        }
    return entries


@settings(max_examples=150, deadline=None)
@given(boundary_sets())
def test_chaining_matches_networkx_simple_paths(entries: dict[int, dict]) -> None:
    ours = chain_boundaries(
        {
            sid: BoundaryEntry(
                sid, e["polyline"], 0, tuple(e["predecessors"]), tuple(e["successors"])
            )
            for sid, e in entries.items()
        }
    )
    theirs = reference_paths(entries)  # networkx all_simple_paths, then simplify(0.2)
    assert len(ours) == len(theirs)
    for mine, reference in zip(ours, theirs, strict=True):
        simplified = shapely.simplify(shapely.LineString(mine), 0.2, preserve_topology=True)
        assert np.array_equal(shapely.get_coordinates(simplified, include_z=True),
                              np.array(reference.coords))  # fmt: skip


@st.composite
def crossing_shapes(draw: st.DrawFn) -> shapely.Polygon:
    n = draw(st.integers(3, 7))
    centimetres = st.integers(-2000, 2000).map(lambda v: v / 100)  # map precision
    xy = draw(st.lists(st.tuples(centimetres, centimetres), min_size=n, max_size=n, unique=True))
    hull = shapely.convex_hull(shapely.MultiPoint(xy))
    return hull


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(st.lists(crossing_shapes(), min_size=1, max_size=4))
def test_long_axis_matches_the_literal_min_area_rectangle(shapes: list) -> None:
    shapes = [s for s in shapes if isinstance(s, shapely.Polygon) and s.area > 1e-3]
    if not shapes:
        return
    geoms = np.array([shapely.MultiPolygon([s]) for s in shapes], dtype=object)
    ours = long_axis(geoms)
    for axis, shape in zip(ours, geoms, strict=True):
        # The same rectangle wins (ties included); the vectors agree up to rounding.
        np.testing.assert_allclose(axis, reference_long_axis(shape), rtol=0, atol=1e-9)


def test_long_axis_of_a_rectangle_is_its_long_side() -> None:
    rect = shapely.MultiPolygon([shapely.Polygon([(0, 0), (2, 0), (2, 8), (0, 8)])])
    (axis,) = long_axis(np.array([rect], dtype=object))
    assert abs(axis[0]) < 1e-12 and abs(abs(axis[1]) - 8.0) < 1e-12


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.lists(grid_point, min_size=2, max_size=4, unique=True), min_size=2, max_size=6),
    st.floats(0.05, 0.95),
)
def test_the_dedup_prefilter_never_drops_a_pair_that_reaches_the_iou(
    lines: list, threshold: float
) -> None:
    from mapdata.converters.av2.gt import _iou_may_reach

    strings = np.array([shapely.LineString(np.array(line, float) * 0.7) for line in lines])
    buffers = shapely.buffer(strings, 1.0, cap_style="flat", join_style="mitre")
    i, j = (a.ravel() for a in np.triu_indices(len(lines), 1))
    areas = shapely.area(buffers)
    inter = shapely.area(shapely.intersection(buffers[i], buffers[j]))
    union = areas[i] + areas[j] - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    may = _iou_may_reach(shapely.bounds(buffers), areas, i, j, threshold)
    assert not (iou >= threshold)[~may].any()  # pruned pairs are below the threshold
