"""nuScenes centerlines (docs/gt_rules.md, "nuScenes rules" 4): indexed path against the reference.

On a synthetic map with lane connectors (arcline paths and connectivity read and discretized by
the real devkit), at random poses and both origins: the same centerlines, in the same order,
with the same points. The contracted chaining is checked against networkx on random graphs;
bad records are skipped, counted and named; the path bound names the sample.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from nuscenes.map_expansion.map_api import NuScenesMap

from mapdata.converters.nuscenes import centerline_index
from mapdata.converters.nuscenes.centerline_chain import FrameLanes, centerline_paths
from mapdata.converters.nuscenes.map_index import MapIndex
from mapdata.errors import InputError
from mapdata.geometry import Frame
from mapdata.synthetic.nuscenes import write_nuscenes
from mapdata.types import MapClass
from tests.reference.nuscenes import reference_centerlines

LOCATION = "boston-seaport"
ROI = (-30.0, -15.0, 30.0, 15.0)


def _write(root: Path) -> None:
    write_nuscenes(
        root,
        locations=(LOCATION,),
        num_scenes=1,
        samples_per_scene=2,
        seed=7,
        mask_resolution=None,
        placeholder_files=False,
        lane_connectors=True,
    )


@pytest.fixture(scope="module")
def city(tmp_path_factory: pytest.TempPathFactory) -> tuple[NuScenesMap, MapIndex, np.ndarray]:
    root = tmp_path_factory.mktemp("nuscenes")
    _write(root)
    nmap = NuScenesMap(dataroot=str(root), map_name=LOCATION)
    lane_points = np.concatenate(
        [
            np.array(p)[:, :2]
            for p in nmap.discretize_lanes([r["token"] for r in nmap.lane], 0.5).values()
        ]
    )
    return nmap, MapIndex(nmap, centerlines=True), lane_points


def _pose(x: float, y: float, yaw: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    pose[:2, 3] = (x, y)
    return pose


def _lidar2ego(rng: np.random.Generator) -> np.ndarray:
    matrix = _pose(0.0, 0.0, -math.pi / 2 + rng.normal(0, 0.02))
    matrix[:3, 3] = (rng.uniform(0.5, 1.5), rng.uniform(-0.3, 0.3), 1.8)
    return matrix


def _centerlines(index: MapIndex, frames: list[Frame]) -> list[list[np.ndarray]]:
    found = index.instances_many(frames, ROI, [f"sample{i}" for i in range(len(frames))])
    return [[i.polyline for i in sample if i.class_id == MapClass.CENTERLINE] for sample in found]


def _assert_same(ours: list[np.ndarray], reference: list[np.ndarray]) -> None:
    assert len(ours) == len(reference)
    for mine, theirs in zip(ours, reference, strict=True):
        assert mine.shape == theirs.shape
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-9)


@pytest.mark.slow  # 80 reference frames (~5 s)
def test_matches_the_reference_at_random_poses_both_origins(city) -> None:
    """80 poses on the lanes, one scene batch per origin: count, order and points agree."""
    nmap, index, lane_points = city
    rng = np.random.default_rng(3)
    for origin in ("lidar", "ego"):
        poses = []
        for _ in range(40):
            x, y = lane_points[rng.integers(len(lane_points))] + rng.normal(0, 2, 2)
            poses.append((_pose(x, y, rng.uniform(-math.pi, math.pi)), _lidar2ego(rng)))
        frames = [Frame.from_pose(e2g, origin, l2e) for e2g, l2e in poses]
        batch = _centerlines(index, frames)
        junction_frames = 0
        for (e2g, l2e), ours in zip(poses, batch, strict=True):
            reference = reference_centerlines(nmap, e2g, l2e, ROI, origin)
            _assert_same(ours, reference)
            starts = {tuple(line[0]) for line in reference}
            junction_frames += len(starts) < len(reference)  # paths sharing a root: a fork
        assert junction_frames >= 5  # the enumeration through junctions is exercised


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    fraction=st.floats(0, 1),
    yaw=st.floats(-math.pi, math.pi),
    origin=st.sampled_from(["lidar", "ego"]),
)
def test_property_one_frame_matches_the_reference(city, fraction, yaw, origin) -> None:
    nmap, index, lane_points = city
    x, y = lane_points[int(fraction * (len(lane_points) - 1))]
    e2g, l2e = _pose(x, y, yaw), _lidar2ego(np.random.default_rng(0))
    [ours] = _centerlines(index, [Frame.from_pose(e2g, origin, l2e)])
    _assert_same(ours, reference_centerlines(nmap, e2g, l2e, ROI, origin))


def test_three_classes_have_no_centerlines_and_the_same_other_instances(city) -> None:
    _, index, lane_points = city
    frame = Frame.from_pose(_pose(*lane_points[100], 0.3))
    with_lanes = index.instances_many([frame], ROI, ["s"])[0]
    without = index.instances_many([frame], ROI)[0]
    assert [i.class_id for i in without] == [
        i.class_id for i in with_lanes if i.class_id != MapClass.CENTERLINE
    ]
    assert any(i.class_id == MapClass.CENTERLINE for i in with_lanes)
    assert with_lanes[-1].class_id == MapClass.CENTERLINE  # centerlines come last
    with pytest.raises(ValueError, match="without centerlines"):
        _no_lanes(index).instances_many([frame], ROI, ["s"])


def _no_lanes(index: MapIndex) -> MapIndex:
    clone = MapIndex.__new__(MapIndex)
    clone.__dict__.update(index.__dict__, centerlines=None)
    return clone


def _networkx_paths(
    parts: list[np.ndarray], record_of_part: list[int], links: list[tuple[list[int], list[int]]]
) -> list[np.ndarray]:
    """The rule's graph built literally with networkx, its root-to-leaf paths in order."""
    graph = nx.DiGraph()
    keys = [[tuple(row) for row in np.round(part, 3).tolist()] for part in parts]
    first = {r: keys[record_of_part.index(r)][0] for r in set(record_of_part)}
    last = {r: keys[len(record_of_part) - 1 - record_of_part[::-1].index(r)][-1] for r in first}
    for record, (preds, succs) in enumerate(links):
        for i, owner in enumerate(record_of_part):
            if owner == record:
                for tail, head in itertools.pairwise(keys[i]):
                    graph.add_edge(tail, head)
        for pred in preds:
            graph.add_edge(last[pred], first[record])
        for succ in succs:
            graph.add_edge(last[record], first[succ])
    roots = [n for n, d in graph.in_degree() if d == 0]
    leaves = [n for n, d in graph.out_degree() if d == 0]
    return [np.array(p) for root in roots for p in nx.all_simple_paths(graph, root, leaves)]


Links = list[tuple[list[int], list[int]]]


def _random_frame(data: st.DataObject, records: int) -> tuple[list[np.ndarray], list[int], Links]:
    """Records on a 4 x 4 grid of vertices (so lines share, cross and loop), random links."""
    point = st.tuples(st.integers(0, 3), st.integers(0, 3))
    parts: list[np.ndarray] = []
    record_of_part: list[int] = []
    for record in range(records):
        for _ in range(data.draw(st.integers(1, 2))):
            line = data.draw(st.lists(point, min_size=2, max_size=6))
            parts.append(np.array(line, dtype=np.float64) * 1.5)
            record_of_part.append(record)
    others = st.lists(st.integers(0, records - 1), max_size=3)
    return parts, record_of_part, [(data.draw(others), data.draw(others)) for _ in range(records)]


def _frame_lanes(frames: list[tuple[list[np.ndarray], list[int], Links]]) -> FrameLanes:
    """The chaining input of a batch of frames given as per-frame parts, records and links."""
    parts = [part for frame_parts, _, _ in frames for part in frame_parts]
    offsets = np.cumsum([0, *(len(links) for _, _, links in frames)])
    record_of_part = [
        offset + r for (_, rs, _), offset in zip(frames, offsets[:-1], strict=True) for r in rs
    ]
    incoming = [
        (offset + pred, offset + record)
        for (_, _, links), offset in zip(frames, offsets[:-1], strict=True)
        for record, (preds, _) in enumerate(links)
        for pred in preds
    ]
    outgoing = [
        (offset + record, offset + succ)
        for (_, _, links), offset in zip(frames, offsets[:-1], strict=True)
        for record, (_, succs) in enumerate(links)
        for succ in succs
    ]
    return FrameLanes(
        coords=np.concatenate(parts),
        part_of=np.repeat(np.arange(len(parts)), [len(p) for p in parts]),
        record_of_part=np.array(record_of_part, np.int64),
        frame_of_record=np.repeat(np.arange(len(frames)), [len(links) for _, _, links in frames]),
        incoming=np.array(incoming, np.int64).reshape(-1, 2),
        outgoing=np.array(outgoing, np.int64).reshape(-1, 2),
        frames=len(frames),
    )


@settings(max_examples=300, deadline=None)
@given(data=st.data(), records=st.integers(1, 6))
def test_property_contracted_chaining_equals_networkx(data, records) -> None:
    """Random records and links: the contracted walk yields networkx's paths, in its order."""
    frame = _random_frame(data, records)
    [ours] = centerline_paths(_frame_lanes([frame]))
    expected = _networkx_paths(*frame)
    assert len(ours) == len(expected)
    for mine, theirs in zip(ours, expected, strict=True):
        np.testing.assert_array_equal(mine, theirs)


@settings(max_examples=100, deadline=None)
@given(data=st.data(), records=st.lists(st.integers(1, 5), min_size=2, max_size=5))
def test_property_a_batch_of_frames_is_each_frame_alone(data, records) -> None:
    """Frames chained in one batch (the same vertices in several frames are different nodes)
    give each frame the paths it has alone."""
    frames = [_random_frame(data, count) for count in records]
    batched = centerline_paths(_frame_lanes(frames))
    assert len(batched) == len(frames)
    for frame, paths in zip(frames, batched, strict=True):
        [alone] = centerline_paths(_frame_lanes([frame]))
        assert len(paths) == len(alone)
        for mine, theirs in zip(paths, alone, strict=True):
            np.testing.assert_array_equal(mine, theirs)


def test_path_bound_names_the_sample(city, monkeypatch: pytest.MonkeyPatch) -> None:
    """The bound holds per frame of a scene's batch; the error names the frame past it."""
    _, index, lane_points = city
    lanes = Frame.from_pose(_pose(*lane_points[100], 0.3))
    away = Frame.from_pose(_pose(*(lane_points.min(axis=0) - 1000.0), 0.0))
    assert len(_centerlines(index, [lanes])[0]) > 1
    monkeypatch.setattr(centerline_index, "MAX_PATHS", 1)
    with pytest.raises(InputError, match=r"\[sample1\].*more than 1 root-to-leaf lane paths"):
        _centerlines(index, [away, lanes])


def test_bad_records_are_skipped_counted_and_named(tmp_path: Path, caplog) -> None:
    """A lane without an arcline path, a link to an unknown token, a record without
    connectivity: skipped (or the link dropped), one warning naming them, GT as the rule says."""
    _write(tmp_path)
    path = tmp_path / "maps" / "expansion" / f"{LOCATION}.json"
    document = json.loads(path.read_text())
    no_arcline, unknown_link, no_links = (r["token"] for r in document["lane"][3:6])
    del document["arcline_path_3"][no_arcline]
    document["connectivity"][unknown_link]["outgoing"].append("f" * 32)
    del document["connectivity"][no_links]
    path.write_text(json.dumps(document))
    nmap = NuScenesMap(dataroot=str(tmp_path), map_name=LOCATION)
    with caplog.at_level(logging.WARNING):
        index = MapIndex(nmap, centerlines=True)
    assert index.centerlines is not None
    assert index.centerlines.skipped == {
        "no arcline path": [no_arcline],
        "no connectivity record (no links)": [no_links],
        "connectivity names an unknown token (link dropped)": [f"{unknown_link} -> {'f' * 32}"],
    }
    assert no_arcline not in index.centerlines.tokens
    text = caplog.text
    assert "skipped 1 centerline records: no arcline path" in text and no_arcline in text
    assert no_links in text and unknown_link in text
    # Around the damaged lanes the GT is still the rule's (the reference skips them the same way).
    for token in (no_arcline, unknown_link, no_links):
        polygon = nmap.extract_polygon(nmap.get("lane", token)["polygon_token"])
        x, y = shapely.centroid(polygon).coords[0]
        e2g, l2e = _pose(x, y, 0.7), _lidar2ego(np.random.default_rng(1))
        [ours] = _centerlines(index, [Frame.from_pose(e2g, "lidar", l2e)])
        _assert_same(ours, reference_centerlines(nmap, e2g, l2e, ROI, "lidar"))


@settings(max_examples=200, deadline=None)
@given(
    steps=st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=40),
    monotone=st.booleans(),
)
def test_property_batched_simplify_is_the_topology_preserving_one(steps, monotone) -> None:
    """The plain Douglas-Peucker shortcut for chord-monotone paths changes no result."""
    moves = np.array(steps)
    if monotone:
        moves[:, 0] = np.abs(moves[:, 0]) + 0.01  # every step forward along x
    path = np.round(np.cumsum(np.vstack([[0.0, 0.0], moves]), axis=0), 3)
    assume(not (np.diff(path, axis=0) == 0).all(axis=1).any())  # never on a simple path
    [ours] = centerline_index._simplify([path])
    expected = shapely.simplify(shapely.LineString(path), 0.2, preserve_topology=True)
    np.testing.assert_array_equal(ours, shapely.get_coordinates(expected))


def _damaged_map(root: Path, edit) -> NuScenesMap:
    """The synthetic map with lane connectors, `edit`ed as a JSON document, read by the devkit."""
    _write(root)
    path = root / "maps" / "expansion" / f"{LOCATION}.json"
    document = json.loads(path.read_text())
    edit(document)
    path.write_text(json.dumps(document))
    return NuScenesMap(dataroot=str(root), map_name=LOCATION)


def test_a_zero_length_lane_is_skipped_as_geos_clips_it_and_named(tmp_path: Path, caplog) -> None:
    """A lane whose single arcline path has zero length: GEOS's line ∩ patch is empty, so the
    rule skips the record (its neighbours' paths end and start there); named in the warning."""
    token = ""

    def zero_length(document: dict) -> None:
        nonlocal token
        token = document["lane"][4]["token"]
        first = document["arcline_path_3"][token][0]
        document["arcline_path_3"][token] = [{**first, "segment_length": [0.0, 0.0, 0.0]}]

    nmap = _damaged_map(tmp_path, zero_length)
    with caplog.at_level(logging.WARNING):
        index = MapIndex(nmap, centerlines=True)
    x, y = nmap.arcline_path_3[token][0]["start_pose"][:2]
    for dx, origin in ((0.0, "lidar"), (5.0, "ego"), (-5.0, "lidar")):
        e2g, l2e = _pose(x + dx, y, 0.3), _lidar2ego(np.random.default_rng(2))
        [ours] = _centerlines(index, [Frame.from_pose(e2g, origin, l2e)])
        reference = reference_centerlines(nmap, e2g, l2e, ROI, origin)
        assert len(reference) > 0
        _assert_same(ours, reference)  # before the skip: 6 paths where the reference has 8
    assert index.centerlines is not None
    assert index.centerlines.skipped["zero-length centerline (its points coincide at 1 mm)"] == [
        token
    ]
    assert "zero-length centerline" in caplog.text and token in caplog.text


@pytest.fixture(scope="module")
def back_step_city(tmp_path_factory: pytest.TempPathFactory) -> tuple[NuScenesMap, MapIndex]:
    root = tmp_path_factory.mktemp("back_step")
    write_nuscenes(
        root,
        locations=(LOCATION,),
        num_scenes=1,
        samples_per_scene=2,
        seed=7,
        mask_resolution=None,
        placeholder_files=False,
        lane_connectors=True,
        back_step=True,
    )
    nmap = NuScenesMap(dataroot=str(root), map_name=LOCATION)
    return nmap, MapIndex(nmap, centerlines=True)


def _back_step(nmap: NuScenesMap) -> tuple[np.ndarray, np.ndarray]:
    """Where the synthetic lane steps back (the half millimetre between the two vertices) and
    the lane's direction there."""
    for record in nmap.lane:
        line = np.round(np.array(nmap.discretize_lanes([record["token"]], 0.5)[record["token"]]), 3)
        steps = np.diff(line[:, :2], axis=0)
        back = np.flatnonzero(np.einsum("ij,ij->i", steps[1:], steps[:-1]) < 0)
        if len(back):
            k = int(back[0]) + 1
            return (line[k, :2] + line[k + 1, :2]) / 2, steps[k - 1] / np.linalg.norm(steps[k - 1])
    raise AssertionError("no lane steps back")


def test_the_clip_splits_where_geos_splits_a_back_step(back_step_city) -> None:
    """The opt-in synthetic lane steps back 1 mm after the rounding: GEOS's line ∩ patch splits
    it there, each piece is a part, and where the patch edge runs through the back-step the
    extra part end gives one more path (the plain rectangle clip gave 3 where GEOS gives 4)."""
    nmap, index = back_step_city
    middle, direction = _back_step(nmap)
    yaw = math.atan2(direction[1], direction[0])
    side = np.array([-direction[1], direction[0]])
    counts = []
    for ahead in (-30.0, 30.0, -29.0, 12.0):  # the patch's back or front edge on the step
        for lateral in (0.0, 4.0):
            for origin in ("ego", "lidar"):
                e2g = _pose(*(middle - ahead * direction + lateral * side), yaw)
                l2e = np.eye(4) if origin == "ego" else _pose(0.0, 0.0, -math.pi / 2)
                [ours] = _centerlines(index, [Frame.from_pose(e2g, origin, l2e)])
                reference = reference_centerlines(nmap, e2g, l2e, ROI, origin)
                _assert_same(ours, reference)
                counts.append(len(reference))
    assert min(counts) > 0 and index.centerlines is not None
    assert (~index.centerlines.clip_literally).sum() > len(index.centerlines.tokens) - 3


def test_default_synthetic_lanes_do_not_step_back(city) -> None:
    """The back-step is opt-in: the default synthetic lanes are simple lines."""
    nmap, index, _ = city
    assert index.centerlines is not None and not index.centerlines.clip_literally.any()
    with pytest.raises(AssertionError, match="no lane steps back"):
        _back_step(nmap)


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    ahead=st.floats(-30.002, -29.998),
    lateral=st.floats(-12, 12),
    turn=st.floats(-0.3, 0.3),
    origin=st.sampled_from(["lidar", "ego"]),
)
def test_property_patch_edges_near_the_back_step_match_the_reference(
    back_step_city, ahead, lateral, turn, origin
) -> None:
    """Patch edges through and around the back-step, at slants: the reference's paths."""
    nmap, index = back_step_city
    middle, direction = _back_step(nmap)
    side = np.array([-direction[1], direction[0]])
    e2g = _pose(*(middle - ahead * direction + lateral * side), math.atan2(*direction[::-1]) + turn)
    l2e = np.eye(4) if origin == "ego" else _pose(0.0, 0.0, -math.pi / 2)
    [ours] = _centerlines(index, [Frame.from_pose(e2g, origin, l2e)])
    _assert_same(ours, reference_centerlines(nmap, e2g, l2e, ROI, origin))
