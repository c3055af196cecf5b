"""The indexed nuScenes GT path against the literal reference, on random poses of real-devkit maps.

Same count per class, same order, every instance within 1 cm Chamfer of its counterpart, open
lines running the same way. Chamfer here is between the polylines as curves (100 points by arc
length on one, distance to the other curve): this reference computes in the GT frame, where
GEOS gives other ring vertex sequences than the baseline's chain; the sequences themselves are
tested against the literal chain in test_nuscenes_rings.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nuscenes.map_expansion.map_api import NuScenesMap
from scipy.optimize import linear_sum_assignment

from mapdata.converters.nuscenes.map_index import MapIndex
from mapdata.geometry import Frame
from mapdata.synthetic.nuscenes import write_nuscenes
from mapdata.types import MapClass, MapInstance
from tests.reference.nuscenes import reference_instances

TOLERANCE = 0.01  # m
LOCATION = "boston-seaport"


def one_frame(index: MapIndex, frame: Frame, roi: tuple[float, ...]) -> list[MapInstance]:
    """GT instances of one sample: a batch of one."""
    return index.instances_many([frame], roi)[0]


@pytest.fixture(scope="module")
def city(tmp_path_factory: pytest.TempPathFactory) -> tuple[NuScenesMap, MapIndex, np.ndarray]:
    root = tmp_path_factory.mktemp("nuscenes")
    write_nuscenes(
        root,
        locations=(LOCATION,),
        num_scenes=1,
        samples_per_scene=2,
        scale=1.0,
        seed=7,
        mask_resolution=None,
        placeholder_files=False,
        invalid_polygons=True,
    )
    nmap = NuScenesMap(dataroot=str(root), map_name=LOCATION)
    road_points = np.array([(node["x"], node["y"]) for node in nmap.node])
    return nmap, MapIndex(nmap), road_points


def _pose(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    pose[:3, 3] = (x, y, z)
    return pose


def _lidar2ego(rng: np.random.Generator) -> np.ndarray:
    tilt = rng.normal(0.0, 0.01, 2)
    rotation = _pose(0, 0, -math.pi / 2 + rng.normal(0, 0.02))[:3, :3]
    cx, sx, cy, sy = math.cos(tilt[0]), math.sin(tilt[0]), math.cos(tilt[1]), math.sin(tilt[1])
    rotation = rotation @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rotation = rotation @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = (rng.uniform(0.5, 1.5), rng.uniform(-0.3, 0.3), 1.8)
    return matrix


def _curve_chamfer(a: np.ndarray, b: np.ndarray) -> float:
    line_a, line_b = shapely.LineString(a), shapely.LineString(b)
    fractions = np.linspace(0.0, 1.0, 100)
    on_a = shapely.line_interpolate_point(line_a, fractions, normalized=True)
    on_b = shapely.line_interpolate_point(line_b, fractions, normalized=True)
    return 0.5 * float(
        shapely.distance(on_a, line_b).mean() + shapely.distance(on_b, line_a).mean()
    )


def _same_line(line: np.ndarray, ref: np.ndarray) -> bool:
    """Within 1 cm Chamfer, same closedness, and an open line runs the same way."""
    closed = bool(np.allclose(ref[0], ref[-1], atol=1e-9))
    if closed != bool(np.allclose(line[0], line[-1], atol=1e-9)):
        return False
    if not closed and (
        np.linalg.norm(line[0] - ref[0]) >= TOLERANCE
        or np.linalg.norm(line[-1] - ref[-1]) >= TOLERANCE
    ):
        return False
    return _curve_chamfer(line, ref) < TOLERANCE


def _assert_same(index: MapIndex, nmap: NuScenesMap, ego2global, lidar2ego, roi, origin) -> int:
    """Dividers match in order (record order); crossing and boundary outlines match one to one.

    The outlines come out of a union, whose polygon order is GEOS's artefact of its input, so
    they are paired by least Chamfer (Hungarian); every pair must still be the same line.
    """
    expected = reference_instances(nmap, ego2global, lidar2ego, roi, origin)
    got = one_frame(index, Frame.from_pose(ego2global, origin, lidar2ego), roi)
    for class_id, reference in expected.items():
        ours = [instance.polyline for instance in got if instance.class_id == class_id]
        assert len(ours) == len(reference), f"class {class_id}: {len(ours)} vs {len(reference)}"
        for instance in got:
            closed = bool(np.array_equal(instance.polyline[0], instance.polyline[-1]))
            assert instance.closed == closed
        if class_id == MapClass.DIVIDER or not ours:
            pairs = list(zip(ours, reference, strict=True))
        else:
            cost = np.array([[_curve_chamfer(a, b) for b in reference] for a in ours])
            rows, cols = linear_sum_assignment(cost)
            pairs = [(ours[r], reference[c]) for r, c in zip(rows, cols, strict=True)]
        for line, ref in pairs:
            assert _same_line(line, ref), f"class {class_id}: {line[[0, -1]]} vs {ref[[0, -1]]}"
    return len(got)


@pytest.mark.slow
def test_indexed_path_matches_reference_on_random_poses(city) -> None:
    nmap, index, road_points = city
    rng = np.random.default_rng(2024)
    total = 0
    cases = [("lidar", (-30.0, -15.0, 30.0, 15.0))] * 300 + [
        ("ego", (-30.0, -15.0, 30.0, 15.0))
    ] * 60
    cases += [("lidar", (-20.0, -12.0, 40.0, 9.0))] * 40
    for origin, roi in cases:
        x, y = road_points[rng.integers(len(road_points))] + rng.normal(0.0, 4.0, 2)
        ego2global = _pose(x, y, rng.uniform(-math.pi, math.pi))
        total += _assert_same(index, nmap, ego2global, _lidar2ego(rng), roi, origin)
    assert total > 400 * 5  # the poses do see map elements (about a dozen each)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    fx=st.floats(0.0, 1.0),
    fy=st.floats(0.0, 1.0),
    yaw=st.floats(-math.pi, math.pi),
    origin=st.sampled_from(["ego", "lidar"]),
)
def test_indexed_path_matches_reference_anywhere(
    city, fx: float, fy: float, yaw: float, origin: str
):
    """Any pose on the canvas, on or off the roads, including empty patches."""
    nmap, index, _ = city
    width, height = nmap.canvas_edge
    ego2global = _pose(fx * width, fy * height, yaw)
    lidar2ego = _lidar2ego(np.random.default_rng(0))
    _assert_same(index, nmap, ego2global, lidar2ego, (-30.0, -15.0, 30.0, 15.0), origin)


def test_invalid_records_are_counted_not_used(city) -> None:
    _, index, _ = city
    assert dict(index.skipped) == {"ped_crossing: invalid polygon": 1, "lane: invalid polygon": 1}


def test_fixture_map_is_the_real_devkit_schema(city) -> None:
    nmap, _, _ = city
    assert nmap.version >= "1.3"
    assert Path(nmap.json_fname).name == f"{LOCATION}.json"
    assert len(nmap.road_divider) > 0 and len(nmap.lane_divider) > 0


def test_many_samples_at_once_equal_one_at_a_time(city) -> None:
    """The converter's per-scene call gives bit-identical instances to per-sample calls."""
    _, index, road_points = city
    rng = np.random.default_rng(5)
    frames = []
    for _ in range(40):
        x, y = road_points[rng.integers(len(road_points))] + rng.normal(0.0, 4.0, 2)
        frames.append(
            Frame.from_pose(_pose(x, y, rng.uniform(-math.pi, math.pi)), "lidar", _lidar2ego(rng))
        )
    frames.append(Frame.from_pose(_pose(-5000.0, -5000.0, 0.0)))  # off the map: empty
    roi = (-30.0, -15.0, 30.0, 15.0)
    together = index.instances_many(frames, roi)
    assert together[-1] == [] and index.instances_many([], roi) == []
    for frame, many in zip(frames, together, strict=True):
        single = one_frame(index, frame, roi)
        assert [i.class_id for i in many] == [i.class_id for i in single]
        for a, b in zip(many, single, strict=True):
            assert np.array_equal(a.polyline, b.polyline) and a.closed == b.closed
