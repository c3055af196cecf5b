"""Rendered synthetic camera images: the devkits read them, the map lands where the devkits
project it, the same seed gives the same bytes, and the GT does not change."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mapdata.synthetic import av2_images, nuscenes_images
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.synthetic.camera_render import ImageSettings, scaled_camera
from mapdata.synthetic.nuscenes import IMAGE_HEIGHT, IMAGE_WIDTH, write_nuscenes
from mapdata.synthetic.world_paint import (
    DOUBLE_LINE_GAP,
    KERB_WIDTH,
    LINE_WIDTH,
    SIDEWALK_WIDTH,
    zebra_stripes,
)

NUS_IMAGES = ImageSettings(scale=0.25)
AV2_IMAGES = ImageSettings(scale=0.2)
NUS_CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK")
# Ground farther than this from the drivable area is grass.
GRASS_FROM = KERB_WIDTH + SIDEWALK_WIDTH + 1.0


def _digests(root: Path, pattern: str) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.glob(pattern))
    }


@pytest.fixture(scope="module")
def nus_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("nus")
    write_nuscenes(
        root, num_scenes=2, samples_per_scene=4, seed=5, mask_resolution=None, images=NUS_IMAGES
    )
    return root


@pytest.fixture(scope="module")
def av2_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    split = tmp_path_factory.mktemp("av2") / "val"
    return write_av2_log(split, SyntheticAv2Log("log-cam", seed=3, num_sweeps=4, images=AV2_IMAGES))


# --- colour tests on BGR pixels (the per-frame exposure, tint and haze vary; these do not) ---
def _is_yellow(bgr: np.ndarray) -> np.ndarray:
    return bgr[:, 2] - bgr[:, 0] > 40


def _is_grey(bgr: np.ndarray) -> np.ndarray:
    return bgr.max(axis=1) - bgr.min(axis=1) < 30


def _is_grass(bgr: np.ndarray) -> np.ndarray:
    return (bgr[:, 1] - bgr[:, 2] > 12) & (bgr[:, 1] - bgr[:, 0] > 12)


def _pixels(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    cols, rows = np.round(uv).astype(int).T
    return image[rows, cols].astype(int)


def _ground_grid(centre: np.ndarray, radius: float = 20.0) -> np.ndarray:
    axis = np.arange(-radius, radius + 0.1, 1.0)
    gx, gy = np.meshgrid(axis + centre[0], axis + centre[1])
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def _check(hits: dict[str, list[bool]], minimum: int = 30) -> None:
    for kind, values in hits.items():
        assert len(values) >= minimum, (kind, len(values))
        assert np.mean(values) >= 0.95, (kind, np.mean(values), len(values))


# --- nuScenes ---
def test_nuscenes_devkit_reads_every_image_at_the_recorded_size(nus_root: Path) -> None:
    from nuscenes.nuscenes import NuScenes

    nusc = NuScenes(version="v1.0-mini", dataroot=str(nus_root), verbose=False)
    cameras = [sd for sd in nusc.sample_data if sd["fileformat"] == "jpg"]
    assert len(cameras) == 8 * 6
    width, height = round(IMAGE_WIDTH * NUS_IMAGES.scale), round(IMAGE_HEIGHT * NUS_IMAGES.scale)
    for sd in cameras:
        image = cv2.imread(nusc.get_sample_data_path(sd["token"]))
        assert image is not None and image.shape == (sd["height"], sd["width"], 3) == (
            height,
            width,
            3,
        )
        intrinsic = np.array(nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])[
            "camera_intrinsic"
        ])  # fmt: skip
        assert intrinsic[0, 2] == pytest.approx(816.3 * width / IMAGE_WIDTH)
        assert image.std() > 10  # a picture, not a flat placeholder


def test_nuscenes_map_lands_where_the_devkit_projects_it(nus_root: Path) -> None:
    from nuscenes.map_expansion.map_api import NuScenesMap
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.geometry_utils import view_points
    from pyquaternion import Quaternion

    nusc = NuScenes(version="v1.0-mini", dataroot=str(nus_root), verbose=False)
    maps: dict[str, dict] = {}
    hits: dict[str, list[bool]] = {"yellow": [], "asphalt": [], "grass": [], "bar": [], "gap": []}
    for sd in nusc.sample_data:
        channel = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        if sd["fileformat"] != "jpg":
            continue
        sample = nusc.get("sample", sd["sample_token"])
        location = nusc.get("log", nusc.get("scene", sample["scene_token"])["log_token"])[
            "location"
        ]
        if location not in maps:
            maps[location] = _nuscenes_targets(NuScenesMap(str(nus_root), location))
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        image = cv2.imread(nusc.get_sample_data_path(sd["token"]))
        for kind, points in maps[location].items():
            near = points[np.linalg.norm(points - pose["translation"][:2], axis=1) < 25.0]
            # The devkit's chain: global -> ego (this camera's own ego pose) -> camera -> image.
            xyz = (
                np.column_stack([near, np.zeros(len(near))]).T
                - np.array(pose["translation"])[:, None]
            )
            xyz = Quaternion(pose["rotation"]).rotation_matrix.T @ xyz
            xyz = xyz - np.array(channel["translation"])[:, None]
            xyz = Quaternion(channel["rotation"]).rotation_matrix.T @ xyz
            keep = (xyz[2] > 2.0) & (xyz[2] < 18.0)
            uv = view_points(xyz[:, keep], np.array(channel["camera_intrinsic"]), True)[:2].T
            inside = (
                (uv[:, 0] >= 2)
                & (uv[:, 0] < sd["width"] - 2)
                & (uv[:, 1] >= 2)
                & (uv[:, 1] < sd["height"] - 2)
            )
            if inside.any():
                hits[kind] += _classify(kind, _pixels(image, uv[inside]))
    _check(hits)


def _classify(kind: str, bgr: np.ndarray) -> list[bool]:
    if kind == "yellow":
        return list(_is_yellow(bgr))
    if kind == "grass":
        return list(_is_grass(bgr))
    if kind == "asphalt":
        return list(_is_grey(bgr) & (bgr.mean(axis=1) < 150))
    if kind == "bar":
        return list(_is_grey(bgr) & (bgr.mean(axis=1) > 130))
    return list(_is_grey(bgr) & (bgr.mean(axis=1) < 130))  # gaps between bars


def _bar_targets(crossings: list[np.ndarray], road: shapely.Geometry) -> dict[str, np.ndarray]:
    """Centres of the zebra bars and of the gaps between neighbouring bars."""
    bars, gaps = [], []
    for crossing in crossings:
        centres = np.array([np.mean(bar, axis=0) for bar in zebra_stripes(crossing, road)])
        if len(centres) > 2:
            # Only bars cut by nothing but their own length are full width: skip the two ends.
            bars.append(centres[1:-1])
            gaps.append((centres[1:-2] + centres[2:-1]) / 2)
    return {"bar": np.concatenate(bars), "gap": np.concatenate(gaps)}


def _nuscenes_targets(nusc_map) -> dict[str, np.ndarray]:
    """World points (x, y) of known paint, read through the devkit's map API."""
    crossings = [
        np.asarray(nusc_map.extract_polygon(r["polygon_token"]).exterior.coords)[:-1]
        for r in nusc_map.ped_crossing
    ]
    no_crossing = shapely.buffer(shapely.union_all([shapely.Polygon(c) for c in crossings]), 1.0)
    drivable = shapely.union_all(
        [
            nusc_map.extract_polygon(token)
            for record in nusc_map.drivable_area
            for token in record["polygon_tokens"]
        ]
    )
    yellow, asphalt = [], []
    for record in nusc_map.road_divider:
        line = nusc_map.extract_line(record["line_token"])
        yellow_offset = (DOUBLE_LINE_GAP + LINE_WIDTH) / 2  # the centres of the double line
        for offset, target in ((yellow_offset, yellow), (-yellow_offset, yellow), (1.75, asphalt)):
            curve = shapely.offset_curve(line, offset)
            steps = np.arange(1.0, curve.length - 1.0, 0.7)
            target.append(shapely.get_coordinates(shapely.line_interpolate_point(curve, steps)))
    targets = {"yellow": np.concatenate(yellow), "asphalt": np.concatenate(asphalt)}
    for kind in ("yellow", "asphalt"):
        points = targets[kind]
        targets[kind] = points[~shapely.contains_xy(no_crossing, points[:, 0], points[:, 1])]
    minx, miny, maxx, maxy = drivable.bounds
    grid = _ground_grid(np.array([(minx + maxx) / 2, (miny + maxy) / 2]), (maxx - minx) / 2)
    far = shapely.distance(drivable, shapely.points(grid)) > GRASS_FROM
    targets["grass"] = grid[far]
    return {**targets, **_bar_targets(crossings, drivable)}


def test_nuscenes_images_are_deterministic_and_follow_the_seed(
    nus_root: Path, tmp_path: Path
) -> None:
    again = tmp_path / "again"
    write_nuscenes(
        again, num_scenes=2, samples_per_scene=4, seed=5, mask_resolution=None, images=NUS_IMAGES
    )
    first = _digests(nus_root, "samples/CAM_*/*.jpg")
    assert len(first) == 48
    assert _digests(again, "samples/CAM_*/*.jpg") == first
    assert _digests(again, "v1.0-mini/*.json") == _digests(nus_root, "v1.0-mini/*.json")
    other = tmp_path / "other"
    write_nuscenes(
        other, num_scenes=2, samples_per_scene=4, seed=6, mask_resolution=None, images=NUS_IMAGES
    )
    assert not set(_digests(other, "samples/CAM_*/*.jpg").values()) & set(first.values())


def test_nuscenes_images_change_only_the_camera_records(nus_root: Path, tmp_path: Path) -> None:
    plain = tmp_path / "plain"
    write_nuscenes(plain, num_scenes=2, samples_per_scene=4, seed=5, mask_resolution=None)
    for name in ("ego_pose", "sample", "scene", "sensor", "log", "map"):
        assert (plain / "v1.0-mini" / f"{name}.json").read_bytes() == (
            nus_root / "v1.0-mini" / f"{name}.json"
        ).read_bytes(), name
    assert _digests(plain, "maps/**/*.json") == _digests(nus_root, "maps/**/*.json")
    rendered = json.loads((nus_root / "v1.0-mini" / "calibrated_sensor.json").read_text())
    native = json.loads((plain / "v1.0-mini" / "calibrated_sensor.json").read_text())
    for a, b in zip(rendered, native, strict=True):
        assert {k: v for k, v in a.items() if k != "camera_intrinsic"} == {
            k: v for k, v in b.items() if k != "camera_intrinsic"
        }
        if b["camera_intrinsic"]:
            expected = scaled_camera(np.array(b["camera_intrinsic"]), 1600, 900, NUS_IMAGES.scale)
            np.testing.assert_allclose(a["camera_intrinsic"], expected[0])
    assert all(p.stat().st_size == 0 for p in plain.glob("samples/CAM_*/*.jpg"))


# --- Argoverse 2 ---
def test_av2_loader_finds_and_reads_an_image_of_every_camera_at_every_sweep(
    av2_log: Path,
) -> None:
    from av2.datasets.sensor.av2_sensor_dataloader import AV2SensorDataLoader
    from av2.geometry.camera.pinhole_camera import PinholeCamera
    from av2.utils.io import read_img

    from mapdata.converters.av2.frames import RING_CAMERAS

    loader = AV2SensorDataLoader(av2_log.parent, av2_log.parent)
    sweeps = loader.get_ordered_log_lidar_timestamps(av2_log.name)
    assert len(sweeps) == 4
    for camera in RING_CAMERAS:
        pinhole = PinholeCamera.from_feather(av2_log, camera)
        for sweep in sweeps:
            path = loader.get_closest_img_fpath(av2_log.name, camera, sweep)
            assert path is not None and path.is_file()
            image = read_img(path)
            assert image.shape == (pinhole.height_px, pinhole.width_px, 3)
            assert image.std() > 10
    front = PinholeCamera.from_feather(av2_log, "ring_front_center")
    assert (front.width_px, front.height_px) == (310, 410)  # 0.2 x the native 1550 x 2048


def test_av2_map_lands_where_av2_projects_it(av2_log: Path) -> None:
    from av2.geometry.camera.pinhole_camera import PinholeCamera
    from av2.geometry.se3 import SE3
    from av2.map.map_api import ArgoverseStaticMap

    archive_path = next((av2_log / "map").glob("log_map_archive_*.json"))
    static_map = ArgoverseStaticMap.from_json(archive_path)
    plane = av2_images.ground_plane(json.loads(archive_path.read_text()))
    targets = _av2_targets(static_map)
    hits: dict[str, list[bool]] = {"white": [], "asphalt": [], "grass": [], "bar": [], "gap": []}
    images = sorted((av2_log / "sensors" / "cameras").glob("*/*.jpg"))
    stamps = np.array([int(p.stem) for p in images])
    for path, city_from_ego in zip(images, av2_images.poses_at(av2_log, stamps), strict=True):
        camera = PinholeCamera.from_feather(av2_log, path.parent.name)
        pose = SE3(rotation=city_from_ego[:3, :3], translation=city_from_ego[:3, 3])
        image = cv2.imread(str(path))
        for kind, xy in targets.items():
            near = xy[np.linalg.norm(xy - pose.translation[:2], axis=1) < 26.0]
            if not len(near):
                continue
            z = (plane.offset - near @ plane.normal[:2]) / plane.normal[2]
            city = np.column_stack([near, z])
            uv, points_cam, valid = camera.project_ego_to_img_motion_compensated(
                pose.inverse().transform_point_cloud(city), pose, pose
            )
            # Lines 0.15 m wide are 3 pixels wide at 16 m; zebra bars 0.5 m wide are farther.
            far = 24.0 if kind in ("bar", "gap") else 16.0
            valid &= (points_cam[:, 2] > 2.0) & (points_cam[:, 2] < far)
            valid &= (uv[:, 0] >= 2) & (uv[:, 0] < camera.width_px - 2)
            valid &= (uv[:, 1] >= 2) & (uv[:, 1] < camera.height_px - 2)
            if valid.any():
                bgr = _pixels(image, uv[valid])
                if kind == "white":
                    hits[kind] += list(_is_grey(bgr) & (bgr.mean(axis=1) > 130))
                else:
                    hits[kind] += _classify(kind, bgr)
    _check(hits, minimum=20)


def _av2_targets(static_map) -> dict[str, np.ndarray]:
    """World points (x, y) of known paint, read through av2's map API."""
    drivable = shapely.union_all(
        [shapely.Polygon(area.xyz[:, :2]) for area in static_map.vector_drivable_areas.values()]
    )
    white, asphalt = [], []
    for segment in static_map.vector_lane_segments.values():
        if segment.right_mark_type.value == "SOLID_WHITE":
            line = shapely.LineString(segment.right_lane_boundary.xyz[:, :2])
            steps = np.arange(0.5, line.length - 0.5, 0.5)
            white.append(shapely.get_coordinates(shapely.line_interpolate_point(line, steps)))
        if not segment.is_intersection:
            centre = (segment.right_lane_boundary.xyz + segment.left_lane_boundary.xyz) / 2
            asphalt.append(centre[:, :2])
    crossings = [
        np.concatenate([c.edge1.xyz[:, :2], c.edge2.xyz[::-1, :2]])
        for c in static_map.vector_pedestrian_crossings.values()
    ]
    no_crossing = shapely.buffer(shapely.union_all([shapely.Polygon(c) for c in crossings]), 1.0)
    asphalt_points = np.concatenate(asphalt)
    asphalt_points = asphalt_points[
        ~shapely.contains_xy(no_crossing, asphalt_points[:, 0], asphalt_points[:, 1])
    ]
    minx, miny, maxx, maxy = drivable.bounds
    grid = _ground_grid(np.array([(minx + maxx) / 2, (miny + maxy) / 2]), (maxx - minx) / 2)
    far = shapely.distance(drivable, shapely.points(grid)) > GRASS_FROM
    # (The overlapping pair of crossings has the same width, so their bars line up.)
    return {
        "white": np.concatenate(white),
        "asphalt": asphalt_points,
        "grass": grid[far],
        **_bar_targets(crossings, drivable),
    }


def test_av2_images_are_deterministic_and_leave_the_rest_alone(
    av2_log: Path, tmp_path: Path
) -> None:
    again = write_av2_log(
        tmp_path / "again", SyntheticAv2Log("log-cam", seed=3, num_sweeps=4, images=AV2_IMAGES)
    )
    plain = write_av2_log(tmp_path / "plain", SyntheticAv2Log("log-cam", seed=3, num_sweeps=4))
    rendered = _digests(av2_log, "**/*.*")
    assert _digests(again, "**/*.*") == rendered
    unrendered = _digests(plain, "**/*.*")
    assert sorted(unrendered) == sorted(rendered)  # the same files, by name
    changed = {name for name in rendered if rendered[name] != unrendered[name]}
    images = {name for name in rendered if name.endswith(".jpg")}
    assert changed == images | {"calibration/intrinsics.feather"}


def test_av2_images_need_the_calibration(tmp_path: Path) -> None:
    spec = SyntheticAv2Log("log-x", seed=1, num_sweeps=2, with_calibration=False, images=AV2_IMAGES)
    with pytest.raises(ValueError, match="calibration"):
        write_av2_log(tmp_path, spec)


def test_poses_at_gives_rows_exactly_and_interpolates_between_them(av2_log: Path) -> None:
    import pyarrow.feather as feather

    table = feather.read_table(av2_log / "city_SE3_egovehicle.feather").to_pydict()
    stamps = np.array(table["timestamp_ns"])
    rows = av2_images.poses_at(av2_log, stamps[[3, 4]])
    assert rows[0, 0, 3] == table["tx_m"][3] and rows[1, 2, 3] == table["tz_m"][4]
    middle = av2_images.poses_at(av2_log, np.array([(stamps[3] + stamps[4]) // 2]))[0]
    np.testing.assert_allclose(middle[:3, 3], (rows[0, :3, 3] + rows[1, :3, 3]) / 2, atol=1e-3)
    assert np.abs(middle[:3, :3] - rows[0, :3, :3]).max() < 1e-3


def test_default_image_sizes() -> None:
    assert nuscenes_images.DEFAULT_IMAGES.scale * IMAGE_WIDTH == 640
    assert round(av2_images.DEFAULT_IMAGES.scale * 2048) == 410


@pytest.mark.slow  # converts two small synthetic datasets (~5 s)
def test_rendering_leaves_the_gt_unchanged(nus_root: Path, tmp_path: Path) -> None:
    from mapdata.cli.prepare_nuscenes import main as prepare_nuscenes
    from tests.reference.hashing import DATA_COLUMNS, cache_data_hash

    plain = tmp_path / "plain"
    write_nuscenes(plain, num_scenes=2, samples_per_scene=4, seed=5, mask_resolution=None)
    gt_columns = tuple(c for c in DATA_COLUMNS if c != "cameras")
    hashes = []
    for root in (nus_root, plain):
        out = tmp_path / f"cache-{root.name}"
        argv = ["--root", str(root), "--version", "v1.0-mini", "--split", "mini_train"]
        assert prepare_nuscenes([*argv, "--out", str(out), "--workers", "1"]) == 0
        hashes.append((cache_data_hash(out, gt_columns), cache_data_hash(out, ("cameras",))))
    assert hashes[0][0] == hashes[1][0]
    assert hashes[0][1] != hashes[1][1]  # the camera records carry the rendered size


def test_the_demo_writes_rendered_cameras(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The demo's writers get the default image settings (run here on fewer frames)."""
    from dataclasses import replace

    from mapdata import demo
    from mapdata.synthetic.av2 import write_av2_split

    seen = {}

    def small_nuscenes(root, **kwargs):
        seen["nuscenes"] = kwargs["images"]
        return write_nuscenes(root, **{**kwargs, "num_scenes": 2, "samples_per_scene": 1})

    def small_av2(root, split, logs):
        seen["av2"] = [log.images for log in logs]
        return write_av2_split(root, split, [replace(log, num_sweeps=1) for log in logs])

    monkeypatch.setattr(demo, "write_nuscenes", small_nuscenes)
    monkeypatch.setattr(demo, "write_av2_split", small_av2)
    demo.write_datasets(demo.DemoRun(tmp_path, steps=1, workers=1, seed=0, threads=1))
    assert seen == {
        "nuscenes": nuscenes_images.DEFAULT_IMAGES,
        "av2": [av2_images.DEFAULT_IMAGES] * 2,
    }
    out = capsys.readouterr().out
    assert "six rendered cameras each (640 x 360)" in out
    assert "seven rendered ring cameras at 20 Hz (410 x 310)" in out


@settings(max_examples=200, deadline=None)
@given(
    tilt=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)),
    yaw=st.floats(-np.pi, np.pi),
    pitch=st.floats(-0.4, 0.2),
    height=st.floats(0.5, 3.0),
    focal=st.floats(100.0, 2000.0),
    principal=st.tuples(st.floats(50.0, 1000.0), st.floats(50.0, 1000.0)),
    target=st.tuples(st.floats(2.0, 60.0), st.floats(-20.0, 20.0)),
)
def test_ground_homography_inverts_the_projection_of_ground_points(
    tilt, yaw, pitch, height, focal, principal, target
) -> None:
    """A point on the plane, projected by the pinhole, maps back to its (x, y)."""
    from scipy.spatial.transform import Rotation

    from mapdata.synthetic.camera_render import GroundPlane, ground_homography

    normal = np.array([tilt[0], tilt[1], 1.0]) / np.linalg.norm([tilt[0], tilt[1], 1.0])
    plane = GroundPlane(normal=normal, offset=3.0)
    optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cam2world = np.eye(4)
    cam2world[:3, :3] = Rotation.from_euler("ZY", [yaw, pitch]).as_matrix() @ optical
    ground_below = np.array([10.0, -5.0, 0.0])
    ground_below[2] = (plane.offset - normal[:2] @ ground_below[:2]) / normal[2]
    cam2world[:3, 3] = ground_below + height * normal
    # A ground point `target` ahead / left of the camera (in its heading), on the plane.
    heading = np.array([np.cos(yaw), np.sin(yaw)])
    xy = ground_below[:2] + target[0] * heading + target[1] * np.array([-heading[1], heading[0]])
    point = np.array([*xy, (plane.offset - normal[:2] @ xy) / normal[2]])
    intrinsics = np.array([[focal, 0, principal[0]], [0, focal, principal[1]], [0, 0, 1]])
    in_camera = cam2world[:3, :3].T @ (point - cam2world[:3, 3])
    assume(in_camera[2] > 0.1)
    pixel = intrinsics @ (in_camera / in_camera[2])
    back = ground_homography(cam2world, intrinsics, plane) @ pixel
    np.testing.assert_allclose(back[:2] / back[2], xy, atol=1e-6 * max(1.0, np.abs(xy).max()))


@settings(max_examples=100, deadline=None)
@given(
    depth=st.floats(1.5, 6.0),
    extra=st.floats(1.0, 15.0),
    angle=st.floats(-np.pi, np.pi),
    skew=st.floats(-0.3, 0.3),
)
def test_zebra_bars_lie_in_the_crossing_side_by_side_along_its_long_side(
    depth, extra, angle, skew
) -> None:
    """Bars inside the crossing, not overlapping, one per metre of its long side."""
    width = depth + extra
    c, s = np.cos(angle), np.sin(angle)
    along, across = np.array([c, s]), np.array([-s, c])
    corners = [(0, 0), (depth, skew), (depth, width + skew), (0, width)]
    crossing = np.array([a * along + b * across for a, b in corners]) + 100.0
    polygon = shapely.Polygon(crossing)
    bars = [shapely.Polygon(b) for b in zebra_stripes(crossing, shapely.buffer(polygon, 1.0))]
    assert abs(len(bars) - width) <= 1.5
    assert all(polygon.buffer(1e-6).contains(b) for b in bars)
    assert shapely.union_all(bars).area == pytest.approx(sum(b.area for b in bars), rel=1e-6)
    one_bar = 0.5 * (depth + abs(skew))
    assert abs(sum(b.area for b in bars) - polygon.area / 2) <= one_bar
