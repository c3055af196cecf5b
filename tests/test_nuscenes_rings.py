"""nuScenes crossing and boundary rings: vertex sequences equal to the baseline's chain.

`tests/reference/nuscenes_rings.py` performs docs/gt_rules.md, rule 2's chain of shapely operations
literally, per record; the converter's batched `RingIndex` must give the same lines, vertex
for vertex (count, order, first vertex, coordinates), on hypothesis polygons and on synthetic
maps; a zero-area ring of the union is an instance (rule 3); and on the synthetic nuScenes the
MapTRv2 training targets (`shift_fixed_num_sampled_points_v2`) of every class equal the
literal references'.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.nuscenes import NuScenes
from shapely.geometry import LineString

from mapdata.compat.maptr_lines import MapTRInstanceLines
from mapdata.converters.nuscenes import NuScenesConverter
from mapdata.converters.nuscenes.maps import load_map_index
from mapdata.converters.nuscenes.rings import PatchPose, RingIndex
from mapdata.synthetic.nuscenes import write_nuscenes
from mapdata.types import GTConfig, MapClass, MapSample
from tests.reference.nuscenes import reference_centerlines, reference_instances
from tests.reference.nuscenes_rings import (
    boundary_lines,
    crossing_lines,
    pose_matrix,
    reference_rings,
    to_gt_frame,
)

ROI = (-30.0, -15.0, 30.0, 15.0)
PATCH_SIZE = (60.0, 30.0)  # the baseline's (patch_h, patch_w)
CENTRE = np.array([512.0, 300.0])
LOCATION = "boston-seaport"


def _rectangle(cx: float, cy: float, length: float, width: float, theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, width / 2]
    return local @ np.array([[c, s], [-s, c]]) + [cx, cy]


offset = st.floats(-40.0, 40.0)


@st.composite
def rectangles(draw: st.DrawFn) -> shapely.Polygon:
    """A rotated rectangle near the patch, sometimes with a rectangular hole."""
    cx, cy = CENTRE + [draw(offset), draw(offset)]
    length, width = draw(st.floats(0.5, 30.0)), draw(st.floats(0.5, 12.0))
    theta = draw(st.floats(-math.pi, math.pi))
    exterior = _rectangle(cx, cy, length, width, theta)
    if draw(st.booleans()) and min(length, width) > 2.0:
        return shapely.Polygon(exterior, [_rectangle(cx, cy, length / 3, width / 3, theta)])
    return shapely.Polygon(exterior)


@st.composite
def lane_strips(draw: st.DrawFn) -> tuple[list[shapely.Polygon], shapely.Polygon]:
    """Lanes side by side along a bent spine (sharing their edges vertex for vertex), and the
    road polygon around them, as real maps hold them."""
    count = draw(st.integers(2, 6))
    start = CENTRE + [draw(offset), draw(offset)]
    heading = draw(st.floats(-math.pi, math.pi))
    turns = np.cumsum(draw(st.lists(st.floats(-0.4, 0.4), min_size=count, max_size=count)))
    steps = np.array(draw(st.lists(st.floats(2.0, 12.0), min_size=count, max_size=count)))
    direction = np.stack([np.cos(heading + turns), np.sin(heading + turns)], axis=1)
    spine = np.concatenate([[start], start + np.cumsum(direction * steps[:, None], axis=0)])
    tangent = np.gradient(spine, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    lanes_count = draw(st.integers(1, 4))
    edges = [spine + (k * 3.5) * normal for k in range(lanes_count + 1)]
    lanes = [
        shapely.Polygon(np.concatenate([edges[k], edges[k + 1][::-1]])) for k in range(lanes_count)
    ]
    road = shapely.Polygon(np.concatenate([edges[0], edges[-1][::-1]]))
    return lanes, road


@st.composite
def ring_maps(draw: st.DrawFn) -> tuple[list, list, list]:
    """Crossings, road segments and lanes (in file order), invalid ones included."""
    crossings = draw(st.lists(rectangles(), max_size=5))
    roads = draw(st.lists(rectangles(), max_size=3))
    lanes = draw(st.lists(rectangles(), max_size=3))
    for strip, road in draw(st.lists(lane_strips(), max_size=3)):
        lanes.extend(strip)
        roads.append(road)
    if draw(st.booleans()):
        x, y = CENTRE + [draw(offset), draw(offset)]
        bowtie = shapely.Polygon([(x, y), (x + 6, y + 6), (x + 6, y), (x, y + 6)])
        draw(st.sampled_from([crossings, roads, lanes])).append(bowtie)
    return crossings, roads, lanes


def _valid(polygons: list[shapely.Polygon]) -> list[shapely.Polygon]:
    return [p for p in polygons if p.is_valid]


def _literal(
    crossings: list, roads: list, lanes: list, patch: PatchPose
) -> list[tuple[int, np.ndarray]]:
    patch_box = (patch.x, patch.y, *PATCH_SIZE)
    found = [
        (MapClass.PED_CROSSING, line) for line in crossing_lines(crossings, patch_box, patch.angle)
    ]
    found += [
        (MapClass.BOUNDARY, line) for line in boundary_lines(roads, lanes, patch_box, patch.angle)
    ]
    return [(class_id, to_gt_frame(line)) for class_id, line in found]


def _assert_same_sequences(got: list, expected: list) -> None:
    assert [c for c, _ in got] == [c for c, _ in expected]
    for (_, line), (_, ref) in zip(got, expected, strict=True):
        assert line.shape == ref.shape and np.array_equal(line, ref), (line, ref)


patches = st.builds(
    PatchPose,
    x=st.floats(CENTRE[0] - 10, CENTRE[0] + 10),
    y=st.floats(CENTRE[1] - 10, CENTRE[1] + 10),
    angle=st.floats(-180.0, 180.0),
)


@settings(max_examples=150, deadline=None)
@given(layers=ring_maps(), poses=st.lists(patches, min_size=1, max_size=3))
def test_batched_rings_equal_the_literal_chain_vertex_for_vertex(layers, poses) -> None:
    """Several samples in one batch, each equal to the literal chain run for it alone."""
    crossings, roads, lanes = layers
    index = RingIndex(_valid(crossings), _valid(roads), _valid(lanes))
    for got, patch in zip(index.lines_many(poses, ROI), poses, strict=True):
        _assert_same_sequences(got, _literal(crossings, roads, lanes, patch))


@pytest.fixture(scope="module")
def gap_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("gaps")
    write_nuscenes(
        root,
        locations=(LOCATION,),
        num_scenes=2,
        samples_per_scene=8,
        seed=21,
        mask_resolution=None,
        placeholder_files=False,
        zero_area_rings=True,
    )
    return root


def _samples(root: Path, config: GTConfig) -> list[MapSample]:
    samples = []
    for split in ("mini_train", "mini_val"):
        converter = NuScenesConverter(root, "v1.0-mini", split, config)
        for task in converter.list_tasks().tasks:
            samples += [
                s for s in converter.convert_task(task, frozenset()) if isinstance(s, MapSample)
            ]
    return samples


def _baseline_poses(nusc: NuScenes, token: str) -> tuple[np.ndarray, np.ndarray]:
    """ego2global and lidar2ego of a sample as the baseline builds them (pyquaternion)."""
    lidar = nusc.get("sample_data", nusc.get("sample", token)["data"]["LIDAR_TOP"])
    pose = nusc.get("ego_pose", lidar["ego_pose_token"])
    calibration = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
    return (
        pose_matrix(pose["rotation"], pose["translation"]),
        pose_matrix(calibration["rotation"], calibration["translation"]),
    )


def _tiny_closed_rings(sample: MapSample) -> list[np.ndarray]:
    return [
        np.asarray(line)[:, :2]
        for class_id, line, closed in zip(
            sample.instance_class, sample.instance_polyline, sample.instance_closed, strict=True
        )
        if class_id == MapClass.BOUNDARY
        and closed
        and shapely.area(shapely.Polygon(np.asarray(line)[:, :2])) < 1e-6
    ]


def test_zero_area_boundary_rings_are_instances(gap_root: Path) -> None:
    """The opt-in synthetic case: a 4-vertex hole of ~5e-7 m² in the road union is kept as a
    closed boundary instance, equal to the literal chain's, and nothing is skipped for it."""
    samples = _samples(gap_root, GTConfig(origin="lidar"))
    nusc = NuScenes("v1.0-mini", str(gap_root), verbose=False)
    nmap = NuScenesMap(dataroot=str(gap_root), map_name=LOCATION)
    tiny = 0
    for sample in samples:
        rings = _tiny_closed_rings(sample)
        tiny += len(rings)
        if rings:
            expected = reference_rings(nmap, *_baseline_poses(nusc, sample.sample_id))
            assert any(
                ring.shape == ref.shape and np.allclose(ring, ref, rtol=0, atol=1e-5)
                for ring in rings
                for ref in expected[MapClass.BOUNDARY]
            )
            assert all(len(ring) == 4 for ring in rings)
    assert tiny >= 2
    assert not any(
        "boundary" in reason for reason in load_map_index(str(gap_root), LOCATION).skipped
    )


def test_the_zero_area_case_is_opt_in(tmp_path: Path) -> None:
    """Two road segments per road appended after every other map record, which stay the same."""
    kwargs = {"locations": (LOCATION,), "num_scenes": 1, "mask_resolution": None}
    write_nuscenes(tmp_path / "plain", seed=3, **kwargs)
    write_nuscenes(tmp_path / "gaps", seed=3, zero_area_rings=True, **kwargs)
    plain = NuScenesMap(dataroot=str(tmp_path / "plain"), map_name=LOCATION)
    gaps = NuScenesMap(dataroot=str(tmp_path / "gaps"), map_name=LOCATION)
    roads = len(plain.road_divider)  # one road divider per road
    assert len(gaps.road_segment) == len(plain.road_segment) + 2 * roads
    assert gaps.road_segment[: len(plain.road_segment)] == plain.road_segment
    for layer in ("lane", "ped_crossing", "road_divider", "lane_divider", "node"):
        assert getattr(gaps, layer)[: len(getattr(plain, layer))] == getattr(plain, layer)


# Done when (issue 21): share of instances whose MapTRv2 targets equal the literal references'.
TARGET_SHARE = {
    MapClass.DIVIDER: 0.995,
    MapClass.PED_CROSSING: 0.97,
    MapClass.BOUNDARY: 0.995,
    MapClass.CENTERLINE: 0.995,
}


def _targets(lines: list[np.ndarray], labels: list[int]) -> np.ndarray:
    """shift_fixed_num_sampled_points_v2 of lines in MapTR's axes (x right, y forward)."""
    instances = MapTRInstanceLines(
        [LineString(line) for line in lines], labels, fixed_num=20, patch_size=PATCH_SIZE
    )
    return instances.shift_fixed_num_sampled_points_v2.numpy()


def _to_maptr(line: np.ndarray) -> np.ndarray:
    """GT frame (x forward, y left) to MapTR's nuScenes axes (x right, y forward), exactly."""
    return np.stack([-line[:, 1], line[:, 0]], axis=1)


@pytest.mark.slow  # converts 48 synthetic samples and runs the literal references on each (~30 s)
def test_maptr_targets_equal_the_literal_references(tmp_path: Path) -> None:
    root = tmp_path / "nus"
    write_nuscenes(
        root, num_scenes=6, samples_per_scene=8, seed=21, mask_resolution=None, lane_connectors=True
    )
    config = GTConfig(origin="lidar", classes=("divider", "ped_crossing", "boundary", "centerline"))
    nusc = NuScenes("v1.0-mini", str(root), verbose=False)
    maps: dict[str, NuScenesMap] = {}
    equal = dict.fromkeys(TARGET_SHARE, 0)
    total = dict.fromkeys(TARGET_SHARE, 0)
    for sample in _samples(root, config):
        nmap = maps.setdefault(sample.location, NuScenesMap(str(root), sample.location))
        ego2global, lidar2ego = _baseline_poses(nusc, sample.sample_id)
        expected = reference_rings(nmap, ego2global, lidar2ego)
        expected[MapClass.DIVIDER] = reference_instances(nmap, ego2global, lidar2ego)[0]
        expected[MapClass.CENTERLINE] = reference_centerlines(nmap, ego2global, lidar2ego)
        for class_id in TARGET_SHARE:
            ours = [
                _to_maptr(np.asarray(line)[:, :2])
                for k, line in zip(sample.instance_class, sample.instance_polyline, strict=True)
                if k == class_id
            ]
            refs = [_to_maptr(line) for line in expected[class_id]]
            total[class_id] += max(len(ours), len(refs))
            if len(ours) != len(refs) or not refs:
                continue
            got = _targets(ours, [int(class_id)] * len(ours))
            want = _targets(refs, [int(class_id)] * len(refs))
            equal[class_id] += int(
                np.isclose(got, want, rtol=0, atol=1e-4).all(axis=(1, 2, 3)).sum()
            )
    shares = {MapClass(c).name: f"{equal[c]}/{total[c]}" for c in TARGET_SHARE}
    print("shift_fixed_num_sampled_points_v2 equal to the literal references:", shares)
    for class_id, share in TARGET_SHARE.items():
        assert total[class_id] > 20
        assert equal[class_id] >= share * total[class_id], shares
