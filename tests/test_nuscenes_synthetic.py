"""The synthetic nuScenes writer: what the real devkit loads, determinism, city scale."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.splits import create_splits_scenes

from mapdata.converters.nuscenes.tables import TABLES
from mapdata.synthetic.nuscenes import (
    CAMERAS,
    official_scene_names,
    write_nuscenes,
)
from mapdata.synthetic.nuscenes_map import TokenSource, build_map_json
from mapdata.synthetic.nuscenes_roads import generate_network

# Every table NuScenesMap (devkit 1.2.0) reads.
MAP_TABLES = (
    "polygon",
    "line",
    "node",
    "drivable_area",
    "road_segment",
    "road_block",
    "lane",
    "ped_crossing",
    "walkway",
    "stop_line",
    "carpark_area",
    "road_divider",
    "lane_divider",
    "traffic_light",
    "lane_connector",
    "arcline_path_3",
    "connectivity",
    "canvas_edge",
)


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("nus")
    info = write_nuscenes(root, num_scenes=4, samples_per_scene=8, seed=11)
    return root, info, NuScenes(version="v1.0-mini", dataroot=str(root), verbose=False)


def test_all_tables_and_maps_load_in_the_devkit(written) -> None:
    root, info, nusc = written
    assert sorted(p.stem for p in (root / "v1.0-mini").glob("*.json")) == sorted(TABLES)
    assert len(nusc.sample) == info.num_samples == 32
    for location in ("singapore-onenorth", "boston-seaport"):
        document = json.loads((root / "maps" / "expansion" / f"{location}.json").read_text())
        assert document["version"] == "1.3"
        assert all(table in document for table in MAP_TABLES)
        nmap = NuScenesMap(dataroot=str(root), map_name=location)
        assert len(nmap.lane) > 0 and len(nmap.ped_crossing) > 0
        polygon = nmap.explorer.extract_polygon(nmap.road_segment[0]["polygon_token"])
        assert polygon.is_valid and polygon.area > 0
    for record in nusc.map:
        mask = record["mask"].mask()
        assert mask.dtype == np.uint8 and mask.max() == 255


def test_scenes_are_named_from_the_official_splits(written) -> None:
    _, info, nusc = written
    splits = create_splits_scenes()
    names = [scene["name"] for scene in nusc.scene]
    assert names == official_scene_names("v1.0-mini")[:4]
    assert {n for n in names if n in splits["mini_train"]} == {"scene-0061", "scene-0553"}
    assert {n for n in names if n in splits["mini_val"]} == {"scene-0103", "scene-0916"}
    assert sorted(n for group in info.scene_names.values() for n in group) == sorted(names)
    assert official_scene_names("v1.0-trainval")[:2] == [splits["train"][0], splits["val"][0]]


def test_ego_drives_on_the_roads_at_2hz_with_seven_sensors(written) -> None:
    root, _, nusc = written
    for scene in nusc.scene:
        location = nusc.get("log", scene["log_token"])["location"]
        nmap = NuScenesMap(dataroot=str(root), map_name=location)
        drivable = shapely.union_all(
            [nmap.explorer.extract_polygon(r["polygon_token"]) for r in nmap.road_segment]
        )
        token, stamps, on_road = scene["first_sample_token"], [], []
        while token:
            sample = nusc.get("sample", token)
            assert sorted(sample["data"]) == sorted(["LIDAR_TOP", *CAMERAS])
            lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
            x, y, _ = nusc.get("ego_pose", lidar["ego_pose_token"])["translation"]
            on_road.append(drivable.contains(shapely.Point(x, y)))
            stamps.append(sample["timestamp"])
            token = sample["next"]
        assert all(on_road)
        assert np.all(np.abs(np.diff(stamps) - 500_000) < 5_000)


def test_lidar_and_camera_calibrations_follow_the_real_rig(written) -> None:
    _, _, nusc = written
    for record in nusc.calibrated_sensor:
        w, x, y, z = record["rotation"]
        assert math.isclose(w * w + x * x + y * y + z * z, 1.0, rel_tol=1e-9)
        channel = nusc.get("sensor", record["sensor_token"])["channel"]
        if channel == "LIDAR_TOP":
            assert record["camera_intrinsic"] == []
        else:
            assert np.asarray(record["camera_intrinsic"]).shape == (3, 3)


def _digest(root: Path) -> str:
    """Every file's name and content; a PNG by its decoded pixels, since the deflate stream
    OpenCV's zlib writes for the same pixels differs between CPUs (SIMD code paths)."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.is_file():
            digest.update(str(path.relative_to(root)).encode())
            if path.suffix == ".png":
                pixels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
                digest.update(str(pixels.shape).encode() + pixels.tobytes())
            else:
                digest.update(path.read_bytes())
    return digest.hexdigest()


def test_same_seed_same_bytes_other_seed_other_map(tmp_path: Path) -> None:
    kwargs = {"num_scenes": 2, "samples_per_scene": 3, "mask_resolution": None}
    write_nuscenes(tmp_path / "a", seed=1, **kwargs)
    write_nuscenes(tmp_path / "b", seed=1, **kwargs)
    write_nuscenes(tmp_path / "c", seed=2, **kwargs)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_bad_writer_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="only 10 official scene names"):
        write_nuscenes(tmp_path, num_scenes=11)
    with pytest.raises(ValueError, match="unknown nuScenes locations"):
        write_nuscenes(tmp_path, locations=("atlantis",))


@pytest.mark.slow
def test_city_scale_map() -> None:
    """scale=9 (a 36 x 36 junction grid) is city-sized; counted in memory, without writing."""
    net = generate_network(np.random.default_rng([0, 2, 0]), grid=36)
    document = build_map_json(net, TokenSource(np.random.default_rng(1)), drivable=[])
    assert len(document["road_divider"]) + len(document["lane_divider"]) >= 5000
    assert len(document["line"]) >= 5000 and len(document["polygon"]) >= 3000
    surfaces = len(document["ped_crossing"]) + len(document["road_segment"]) + len(document["lane"])
    assert surfaces >= 3000
    extent = net.extent
    assert 2500 < extent[0] < 4500 and 2500 < extent[1] < 4500  # metres, like the real cities


# The default writer's output before lane connectors existed (seed 5, 2 scenes of 3 samples),
# before the lidar sweeps and the CAN bus expansion (switched off here: they leave every other
# byte as it was, tests/test_nuscenes_synthetic_motion.py). Pinned by file bytes until d03c954
# (where CI passed with it); re-pinned from d03c954's writer with PNGs hashed by their pixels,
# the same content on every CPU.
DEFAULT_DIGEST = "f57b4d72b14962ade4e74d034ae17455ba25c04d9341ddda087a5b72d874e2e9"


def test_default_output_is_unchanged_by_the_lane_connector_option(tmp_path: Path) -> None:
    write_nuscenes(
        tmp_path, num_scenes=2, samples_per_scene=3, seed=5, lidar_sweeps=False, can_bus=False
    )
    assert _digest(tmp_path) == DEFAULT_DIGEST


def test_lane_connectors_follow_the_devkit_format(tmp_path: Path) -> None:
    """The devkit reads and discretizes them; the discretized lanes lie in their polygons;
    junctions have lanes with several outgoing and several incoming connectors; every other
    record is as without connectors."""
    kwargs = {"locations": ("boston-seaport",), "num_scenes": 1, "mask_resolution": None}
    write_nuscenes(tmp_path / "plain", seed=4, **kwargs)
    write_nuscenes(tmp_path / "lanes", seed=4, lane_connectors=True, **kwargs)
    plain = json.loads((tmp_path / "plain/maps/expansion/boston-seaport.json").read_text())
    nmap = NuScenesMap(dataroot=str(tmp_path / "lanes"), map_name="boston-seaport")
    assert len(nmap.lane_connector) > len(nmap.lane) > 0
    lanes_json = json.loads((tmp_path / "lanes/maps/expansion/boston-seaport.json").read_text())
    for layer in ("road_segment", "lane", "ped_crossing", "road_divider", "lane_divider"):
        assert lanes_json[layer] == plain[layer]
    assert lanes_json["node"][: len(plain["node"])] == plain["node"]
    plain_polygons = {p["token"]: p for p in plain["polygon"]}
    for record in nmap.lane:
        polygon = nmap.get("polygon", record["polygon_token"])
        assert polygon == plain_polygons[record["polygon_token"]]
    shapes = set()
    tokens = [r["token"] for r in nmap.lane + nmap.lane_connector]
    lane_tokens = {r["token"] for r in nmap.lane}
    for token, poses in nmap.discretize_lanes(tokens, 0.5).items():
        shapes.update(path["shape"] for path in nmap.get_arcline_path(token))
        layer = "lane" if token in lane_tokens else "lane_connector"
        record = nmap.get(layer, token)
        polygon = nmap.extract_polygon(record["polygon_token"]).buffer(1e-6)
        assert shapely.contains_xy(polygon, np.array(poses)[:, :2]).all()
    assert {"LSL", "RSR", "LSR"} <= shapes  # left and right arcs and straight pieces
    outgoing = [len(nmap.get_outgoing_lane_ids(r["token"])) for r in nmap.lane]
    incoming = [len(nmap.get_incoming_lane_ids(r["token"])) for r in nmap.lane]
    assert max(outgoing) >= 3 and max(incoming) >= 3
    for connector in nmap.lane_connector:
        [source] = nmap.get_incoming_lane_ids(connector["token"])
        [target] = nmap.get_outgoing_lane_ids(connector["token"])
        assert connector["token"] in nmap.get_outgoing_lane_ids(source)
        assert connector["token"] in nmap.get_incoming_lane_ids(target)
