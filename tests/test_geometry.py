"""Frames, patches, SE(3), ring orientation and outline extraction."""

from __future__ import annotations

import math

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.geometry import (
    Frame,
    line_parts,
    polygon_outlines,
    roi_box,
    yaw_from_rotation,
)
from mapdata.geometry_batch import transform_points_se3

ROI = (-30.0, -15.0, 30.0, 15.0)


def pose(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:3, 3] = [x, y, z]
    return out


def signed_area(coords: np.ndarray) -> float:
    x, y = coords[:, 0], coords[:, 1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def test_patch_of_rotated_ego_has_forward_extent_along_heading() -> None:
    frame = Frame.from_pose(pose(100.0, 50.0, math.pi / 2))
    patch = frame.patch(ROI)
    # Heading +y: 60 m along global y, 30 m along global x.
    x0, y0, x1, y1 = patch.bounds
    assert np.allclose([x0, y0, x1, y1], [85.0, 20.0, 115.0, 80.0])
    back = frame.to_frame(patch)
    assert back.equals_exact(roi_box(ROI), tolerance=1e-9) or back.normalize().equals_exact(
        roi_box(ROI).normalize(), tolerance=1e-9
    )


def test_lidar_origin_relabels_axes() -> None:
    # Lidar rotated -90° about z in the ego (x right, y forward, as on nuScenes LIDAR_TOP).
    lidar2ego = pose(1.0, 0.0, -math.pi / 2)
    frame = Frame.from_pose(pose(0.0, 0.0, 0.0), origin="lidar", ego_from_lidar=lidar2ego)
    assert frame.center_xy == (1.0, 0.0)
    assert math.isclose(frame.heading, 0.0, abs_tol=1e-12)
    # A point 5 m ahead of the ego is (x_fwd, y_left) = (4, 0) in the lidar-origin frame.
    assert np.allclose(frame.to_frame_xy(np.array([[5.0, 0.0]])), [[4.0, 0.0]])


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-1e4, 1e4),
    st.floats(-1e4, 1e4),
    st.floats(-math.pi, math.pi),
    st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=10),
)
def test_frame_round_trip(x: float, y: float, yaw: float, pts: list) -> None:
    frame = Frame.from_pose(pose(x, y, yaw))
    local = np.array(pts)
    assert np.allclose(frame.to_frame_xy(frame.to_global_xy(local)), local, atol=1e-6)
    assert math.isclose(yaw_from_rotation(pose(0, 0, yaw)[:3, :3]), yaw, abs_tol=1e-9) or (
        math.isclose(abs(yaw), math.pi, abs_tol=1e-9)
    )


def test_se3_inverse_brings_points_back() -> None:
    city_from_ego = pose(10.0, -4.0, 0.3, z=2.0)
    points = np.array([[1.0, 2.0, 3.0], [-5.0, 0.0, 0.5]])
    in_city = transform_points_se3(points, city_from_ego)
    back = transform_points_se3(in_city, np.linalg.inv(city_from_ego))
    assert np.allclose(back, points)
    assert np.allclose(in_city[:, 2], points[:, 2] + 2.0)


def test_outline_inside_grown_box_is_one_closed_clockwise_ring() -> None:
    square = shapely.box(0.0, 0.0, 4.0, 2.0)
    lines = polygon_outlines(square, roi_box(ROI, 0.2), exterior_cw=True)
    assert len(lines) == 1
    ring = lines[0]
    assert np.array_equal(ring[0], ring[-1])
    assert signed_area(ring) < 0  # clockwise
    ccw = polygon_outlines(square, roi_box(ROI, 0.2), exterior_cw=False)[0]
    assert signed_area(ccw) > 0


def test_hole_is_counter_clockwise_when_exterior_is_clockwise() -> None:
    outer = shapely.box(-10, -10, 10, 10)
    donut = outer.difference(shapely.box(-2, -2, 2, 2))
    lines = polygon_outlines(donut, roi_box(ROI, 0.2), exterior_cw=True)
    assert len(lines) == 2
    assert signed_area(lines[0]) < 0 and signed_area(lines[1]) > 0


def test_shrunk_box_cuts_patch_border_edges_away() -> None:
    # A road polygon clipped at the patch's front edge: after the shrunk-box intersection the
    # border edge is gone and the outline is one open line (merged across the ring's start).
    road = shapely.box(10.0, -5.0, 30.0, 5.0)
    lines = polygon_outlines(road, roi_box(ROI, -0.2), exterior_cw=True)
    assert len(lines) == 1
    line = lines[0]
    assert not np.array_equal(line[0], line[-1])
    assert line[:, 0].max() <= 29.8 + 1e-9
    assert math.isclose(shapely.LineString(line).length, 20.0 - 0.2 + 10.0 + 20.0 - 0.2)


def test_line_parts_drops_points_and_keeps_order() -> None:
    geom = shapely.GeometryCollection(
        [
            shapely.Point(0, 0),
            shapely.LineString([(0, 0), (1, 0)]),
            shapely.MultiLineString([[(2, 0), (3, 0)], [(4, 0), (5, 1)]]),
        ]
    )
    parts = line_parts(geom)
    assert [p[0, 0] for p in parts] == [0.0, 2.0, 4.0]
    assert line_parts(shapely.LineString()) == []
