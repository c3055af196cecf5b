"""Camera inputs of `MapDataset(..., cameras=...)`: the images and matrices, checked against
the devkits' own projections (nuScenes' calibrated_sensor / ego_pose chain and `view_points`,
av2's `PinholeCamera`), the real AV2 fixture's calibration, the errors, the augmentation."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata import CameraConfig, MapDataset
from mapdata.cache.reader import MapCache
from mapdata.cameras.decode import reduction_factor
from mapdata.cameras.jitter import colour_jitter, jitter_rng
from mapdata.cameras.matrices import inverse_rigid, project, resize_intrinsics
from mapdata.cameras.reader import CameraReader
from mapdata.cameras.source import CameraSource
from mapdata.converters.registry import get_profile
from mapdata.errors import InputError
from mapdata.types import CameraRecord, MapSample
from tests.camera_caches import NUS_VERSION, CameraCaches, write_camera_caches

MAX_ERROR_PX = 0.5


@pytest.fixture(scope="module")
def caches(tmp_path_factory: pytest.TempPathFactory) -> CameraCaches:
    return write_camera_caches(tmp_path_factory.mktemp("cams"))


def _gt_points(sample: MapSample, ground: float) -> np.ndarray:
    """Every GT vertex of the sample, z = `ground` where the GT is flat (nuScenes)."""
    points = np.concatenate([np.asarray(p, np.float64) for p in sample.instance_polyline])
    if not points[:, 2].any():
        points[:, 2] = ground
    return points


def _resized(uv: np.ndarray, scale_xy: np.ndarray) -> np.ndarray:
    """Native-image pixels in an image resized by (sx, sy), pixel centres at integers."""
    return uv * scale_xy + (scale_xy - 1.0) / 2.0


# --- nuScenes: the devkit's chain ------------------------------------------------------------


@pytest.mark.parametrize("scale", [1.0, None])
def test_nuscenes_ego2img_equals_the_devkit_projection(caches: CameraCaches, scale) -> None:
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.geometry_utils import view_points
    from pyquaternion import Quaternion

    nusc = NuScenes(NUS_VERSION, str(caches.nus_root), verbose=False)
    source = CameraSource(caches.nus_cache, CameraConfig(scale=scale))
    gt = MapCache(caches.nus_cache)
    assert gt.config.origin == "lidar"
    checked = 0
    for index in range(len(gt)):
        sample = gt[index]
        inputs = source.geometry(index)
        record = nusc.get("sample", sample.sample_id)
        lidar = nusc.get("sample_data", record["data"]["LIDAR_TOP"])
        lidar_cs = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
        lidar_pose = nusc.get("ego_pose", lidar["ego_pose_token"])
        # The ground (ego z = 0) seen from the lidar: along its z axis, -t_z / R_zz.
        r_zz = Quaternion(lidar_cs["rotation"]).rotation_matrix[2, 2]
        assert inputs.ground_z == pytest.approx(-lidar_cs["translation"][2] / r_zz, abs=1e-9)
        points = _gt_points(sample, inputs.ground_z)
        assert len(points)
        # GT axes -> LIDAR_TOP axes: (x_l, y_l, z_l) = (-y, x, z).
        cloud = np.stack([-points[:, 1], points[:, 0], points[:, 2]])
        cloud = Quaternion(lidar_cs["rotation"]).rotation_matrix @ cloud
        cloud += np.array(lidar_cs["translation"])[:, None]
        cloud = Quaternion(lidar_pose["rotation"]).rotation_matrix @ cloud
        cloud += np.array(lidar_pose["translation"])[:, None]
        for k, name in enumerate(get_profile("nuscenes").cameras):
            assert inputs.names[k] == name
            cam = nusc.get("sample_data", record["data"][name])
            cam_pose = nusc.get("ego_pose", cam["ego_pose_token"])
            cam_cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
            pts = cloud - np.array(cam_pose["translation"])[:, None]
            pts = Quaternion(cam_pose["rotation"]).rotation_matrix.T @ pts
            pts = pts - np.array(cam_cs["translation"])[:, None]
            pts = Quaternion(cam_cs["rotation"]).rotation_matrix.T @ pts
            in_front = pts[2] > 1.0
            expected = view_points(pts, np.array(cam_cs["camera_intrinsic"]), normalize=True)
            size = np.array([cam["width"], cam["height"]], float)
            returned = np.round(size * (1.0 if scale == 1.0 else 0.5))
            expected_uv = _resized(expected[:2].T, returned / size)
            uv, depth = project(inputs.ego2img[k], points)
            np.testing.assert_allclose(depth[in_front], pts[2][in_front], rtol=1e-5, atol=1e-4)
            error = np.abs(uv[in_front] - expected_uv[in_front])
            assert error.max(initial=0.0) < MAX_ERROR_PX
            checked += int(in_front.sum())
    assert checked > 100


def test_nuscenes_camera_poses_differ_from_the_lidar_pose(caches: CameraCaches) -> None:
    """The motion between the lidar and the camera times is in ego2img (not the sample pose
    reused): the synthetic drive moves, so its cameras' ego poses differ from the sweep's."""
    sample = MapCache(caches.nus_cache)[1]
    moved = [np.abs(c.ego2global[:3, 3] - sample.ego2global[:3, 3]).max() for c in sample.cameras]
    assert max(moved) > 0.01
    reader = CameraSource(caches.nus_cache, CameraConfig()).reader
    still = dataclasses.replace(
        sample,
        cameras=[dataclasses.replace(c, ego2global=sample.ego2global) for c in sample.cameras],
    )
    assert not np.allclose(reader.geometry(sample).ego2img, reader.geometry(still).ego2img)


# --- AV2: av2's PinholeCamera ------------------------------------------------------------------


@pytest.mark.parametrize("scale", [1.0, None])
def test_av2_ego2img_equals_pinhole_camera_motion_compensated(caches: CameraCaches, scale) -> None:
    from av2.geometry.camera.pinhole_camera import PinholeCamera
    from av2.geometry.se3 import SE3
    from av2.utils.io import read_city_SE3_ego

    source = CameraSource(caches.av2_cache, CameraConfig(scale=scale))
    gt = MapCache(caches.av2_cache)
    log_dir = caches.av2_root / "val" / "log-cam"
    poses = read_city_SE3_ego(log_dir)
    width, height = source.reader.canvas(source.reader.records(gt[0]), "")
    pad = max(max(c.width, c.height) for c in gt[0].cameras)
    for index in range(len(gt)):
        sample = gt[index]
        inputs = source.geometry(index)
        lidar_t = int(sample.sample_id.rsplit("/", 1)[1])
        points = _gt_points(sample, 0.0)
        for k, record in enumerate(source.reader.records(sample)):
            camera = PinholeCamera.from_feather(log_dir, record.name)
            expected, points_cam, _ = camera.project_ego_to_img_motion_compensated(
                points, poses[record.timestamp_ns], poses[lidar_t]
            )
            assert isinstance(poses[lidar_t], SE3)
            size = np.array([record.width, record.height], float)
            returned = size if scale == 1.0 else np.round(size * 0.3)
            expected_uv = _resized(expected, returned / size)
            uv, _ = project(inputs.ego2img[k], points)
            in_front = points_cam[:, 2] > 1.0
            assert in_front.any()
            assert np.abs(uv[in_front] - expected_uv[in_front]).max() < MAX_ERROR_PX
    # Padded to the square of the longest side, then scaled: one size for every camera.
    factor = 1.0 if scale == 1.0 else 0.3
    assert (width, height) == (round(pad * factor), round(pad * factor))


def _fixture_sample(log_dir: Path, offset_ns: int) -> MapSample:
    """A sample of the real log at its 100th pose with all seven ring cameras from the log's
    real calibration, the images taken `offset_ns` later (the pose there interpolated as the
    converter does): what a sensor conversion records, for a log shipped without images."""
    from mapdata.converters.av2.frames import poses_at, read_calibration, read_poses

    poses = read_poses(log_dir)
    calibration = read_calibration(log_dir)
    assert calibration is not None
    t = int(poses.timestamps_ns[100])
    (sample_pose,), _ = poses_at(poses, np.array([t]))
    (camera_pose,), _ = poses_at(poses, np.array([t + offset_ns]))
    cameras = []
    for name in get_profile("av2").cameras:
        intrinsics, width, height = calibration.cameras[name]
        cameras.append(
            CameraRecord(
                name,
                f"val/{log_dir.name}/sensors/cameras/{name}/{t + offset_ns}.jpg",
                t + offset_ns,
                width,
                height,
                intrinsics,
                calibration.ego_from_sensor[name],
                camera_pose,
            )
        )
    return MapSample(
        f"{log_dir.name}/{t}", "av2", "val", log_dir.name, "PIT", t, sample_pose, np.eye(4), cameras
    )


def test_av2_ego2img_with_the_real_fixture_calibration(av2_sensor_val: Path) -> None:
    """Log 7fab2350's real calibration feathers (seven ring cameras, the portrait front one
    included) and poses: ego2img equals PinholeCamera.project_ego_to_img_motion_compensated."""
    from av2.geometry.camera.pinhole_camera import PinholeCamera
    from av2.geometry.se3 import SE3

    log_dir = av2_sensor_val / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
    offset = 30_000_000  # 30 ms between the sweep and the images: the ego moves
    sample = _fixture_sample(log_dir, offset)
    reader = CameraReader("av2", "ego", CameraConfig(), av2_sensor_val.parent, "fixture")
    inputs = reader.geometry(sample)
    assert reader.canvas(sample.cameras, "") == (614, 614)  # 2048 x 2048, then x0.3
    grid = np.stack(np.meshgrid(np.arange(-30, 31, 2.0), np.arange(-15, 16, 2.0)), -1)
    points = np.c_[grid.reshape(-1, 2), np.full(grid.size // 2, -0.33)]
    se3 = [SE3(sample.ego2global[:3, :3], sample.ego2global[:3, 3])]
    se3.append(SE3(sample.cameras[0].ego2global[:3, :3], sample.cameras[0].ego2global[:3, 3]))
    for k, record in enumerate(sample.cameras):
        camera = PinholeCamera.from_feather(log_dir, record.name)
        expected, points_cam, _ = camera.project_ego_to_img_motion_compensated(
            points, se3[1], se3[0]
        )
        size = np.array([record.width, record.height], float)
        expected_uv = _resized(expected, np.round(size * 0.3) / size)
        uv, _ = project(inputs.ego2img[k], points)
        in_front = points_cam[:, 2] > 1.0
        assert in_front.sum() > 10
        assert np.abs(uv[in_front] - expected_uv[in_front]).max() < MAX_ERROR_PX
        # Ignoring the motion would be off by more than the tolerance: the check has teeth.
        static, _, _ = camera.project_ego_to_img(points)
        static_uv = _resized(static, np.round(size * 0.3) / size)
        assert np.abs(static_uv[in_front] - expected_uv[in_front]).max() > MAX_ERROR_PX


# --- the dataset's samples and batches -------------------------------------------------------


def test_batches_carry_every_camera_in_the_baseline_order(caches: CameraCaches) -> None:
    dataset = MapDataset(caches.nus_cache, cameras=CameraConfig())
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=3, num_workers=1, collate_fn=dataset.collate
    )
    batch = next(iter(loader))
    first = dataset.cameras.cache[0].cameras[0]  # type: ignore[union-attr]
    width, height = round(first.width * 0.5), round(first.height * 0.5)
    assert batch["images"].shape == (3, 6, 3, height, width)
    assert batch["images"].dtype == torch.uint8
    assert batch["cam_intrinsics"].shape == (3, 6, 3, 3)
    assert batch["cam2ego"].shape == batch["ego2img"].shape == (3, 6, 4, 4)
    assert batch["ego2img"].dtype == batch["ground_z"].dtype == torch.float32
    assert batch["ground_z"].shape == (3,)
    assert batch["points"].shape[0] == 3  # the GT keys are still there
    # Per-sample access gives the same tensors as the batched path.
    single = dataset.collate([dataset[0], dataset[1], dataset[2]])
    for key in ("images", "cam_intrinsics", "cam2ego", "ego2img", "ground_z"):
        assert torch.equal(single[key], batch[key]), key
    # The pixels are the file's, RGB, at the returned size.
    sample = dataset[1]
    names = sample.cameras.names
    assert names == get_profile("nuscenes").cameras
    path = sample.cameras.paths[names.index("CAM_BACK")]
    assert "CAM_BACK/" in path.as_posix()
    bgr = cv2.resize(cv2.imread(str(path)), (width, height), interpolation=cv2.INTER_AREA)
    rgb = sample.cameras.images[names.index("CAM_BACK")].transpose(1, 2, 0)
    assert np.abs(rgb.astype(int) - bgr[..., ::-1].astype(int)).mean() < 3.0


def test_av2_images_are_padded_to_one_square_canvas(caches: CameraCaches) -> None:
    sample = MapDataset(caches.av2_cache, cameras=CameraConfig())[0]
    images = sample.cameras.images
    assert images.shape[0] == 7 and images.shape[2] == images.shape[3]
    front = sample.cameras.names.index("ring_front_center")  # portrait: padded on the right
    record = next(c for c in MapCache(caches.av2_cache)[0].cameras if c.name == "ring_front_center")
    assert record.width < record.height
    width = round(record.width * 0.3)
    assert not images[front, :, :, width:].any()  # black padding
    assert (
        images[front, :, :, width - 1].any() and images[front].all(axis=0)[:, :width].mean() > 0.9
    )


def test_a_given_root_replaces_the_recorded_one(caches: CameraCaches, tmp_path: Path) -> None:
    moved = tmp_path / "moved"
    shutil.copytree(caches.nus_root, moved)
    before = MapDataset(caches.nus_cache, cameras=CameraConfig())[0].cameras
    after = MapDataset(caches.nus_cache, cameras=CameraConfig(root=moved))[0].cameras
    assert after.paths[0].is_relative_to(moved)
    assert np.array_equal(before.images, after.images)


def test_the_manifest_records_the_dataset_root(caches: CameraCaches) -> None:
    manifest = json.loads((caches.nus_cache / "manifest.json").read_text())
    assert manifest["dataset_root"] == str(caches.nus_root.resolve())
    manifest = json.loads((caches.av2_cache / "manifest.json").read_text())
    assert manifest["dataset_root"] == str(caches.av2_root.resolve())


# --- errors -------------------------------------------------------------------------------------


def _broken_copy(caches: CameraCaches, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the nuScenes dataset and its cache, the cache pointing at the copy."""
    root, cache = tmp_path / "nus", tmp_path / "cache"
    shutil.copytree(caches.nus_root, root)
    shutil.copytree(caches.nus_cache, cache)
    manifest = json.loads((cache / "manifest.json").read_text())
    manifest["dataset_root"] = str(root)
    (cache / "manifest.json").write_text(json.dumps(manifest))
    return root, cache


def _image(cache: Path, root: Path, index: int, name: str) -> tuple[Path, str]:
    sample = MapCache(cache)[index]
    record = next(c for c in sample.cameras if c.name == name)
    return root / record.path, sample.sample_id


def test_a_missing_image_is_an_error_naming_file_and_sample(
    caches: CameraCaches, tmp_path: Path
) -> None:
    root, cache = _broken_copy(caches, tmp_path)
    path, sample_id = _image(cache, root, 2, "CAM_BACK_LEFT")
    path.unlink()
    dataset = MapDataset(cache, cameras=CameraConfig())
    dataset[1]  # other samples read
    with pytest.raises(InputError, match="camera image missing") as error:
        dataset.__getitems__([0, 2])
    assert str(path) in str(error.value) and sample_id in str(error.value)


@pytest.mark.parametrize(
    "damage, problem",
    [
        (lambda data: data[: len(data) // 2], "truncated"),
        (lambda data: b"not an image at all", "could not be decoded"),
    ],
)
def test_an_unreadable_image_is_an_error(
    caches: CameraCaches, tmp_path: Path, damage, problem: str
) -> None:
    root, cache = _broken_copy(caches, tmp_path)
    path, sample_id = _image(cache, root, 0, "CAM_FRONT")
    path.write_bytes(damage(path.read_bytes()))
    with pytest.raises(InputError, match=problem) as error:
        MapDataset(cache, cameras=CameraConfig())[0]
    assert str(path) in str(error.value) and sample_id in str(error.value)


def test_an_image_of_another_size_than_recorded_is_an_error(
    caches: CameraCaches, tmp_path: Path
) -> None:
    root, cache = _broken_copy(caches, tmp_path)
    path, _ = _image(cache, root, 0, "CAM_FRONT")
    image = cv2.imread(str(path))
    cv2.imwrite(str(path), cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2)))
    with pytest.raises(InputError, match="the cache records"):
        MapDataset(cache, cameras=CameraConfig(scale=1.0))[0]


def test_no_dataset_root_is_an_error_naming_the_manifest(
    caches: CameraCaches, tmp_path: Path
) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(caches.nus_cache, cache)
    manifest = json.loads((cache / "manifest.json").read_text())
    manifest["dataset_root"] = None
    (cache / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=r"no dataset_root recorded.*CameraConfig\(root="):
        MapDataset(cache, cameras=CameraConfig())
    with pytest.raises(InputError, match="not a folder"):
        MapDataset(cache, cameras=CameraConfig(root=tmp_path / "nowhere"))
    MapDataset(cache, cameras=CameraConfig(root=caches.nus_root))  # a given root works


def test_a_cache_without_camera_records_is_refused_at_open(tmp_path: Path) -> None:
    """As an AV2 `--frames poses` cache: samples with no camera records."""
    from mapdata.cache.writer import CacheWriter
    from mapdata.sample import make_sample
    from mapdata.types import GTConfig

    config = GTConfig()
    sample = make_sample(
        sample_id="log/1",
        dataset="av2",
        split="val",
        scene_id="log",
        location="PIT",
        timestamp_ns=1,
        ego2global=np.eye(4),
        lidar2ego=None,
        cameras=[],
        instances=[],
        config=config,
    )
    with CacheWriter(tmp_path / "cache", config, "av2", "val", dataset_root=tmp_path) as writer:
        writer.add(sample)
    with pytest.raises(InputError, match=r"\[log/1\]: sample has no camera records"):
        MapDataset(tmp_path / "cache", cameras=CameraConfig())


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scale": 0},
        {"scale": 1.5},
        {"scale": float("nan")},
        {"pad_to": (0, 10)},
        {"pad_to": (10,)},
        {"colour_jitter": 1.0},
        {"colour_jitter": -0.1},
        {"seed": -1},
    ],
)
def test_bad_camera_configs_are_refused(kwargs) -> None:
    with pytest.raises(ValueError, match="CameraConfig"):
        CameraConfig(**kwargs)


def test_a_pad_canvas_smaller_than_a_camera_is_an_error(caches: CameraCaches) -> None:
    with pytest.raises(InputError, match="larger than the pad canvas"):
        MapDataset(caches.av2_cache, cameras=CameraConfig(pad_to=(100, 100)))


# --- augmentation -----------------------------------------------------------------------------


def test_colour_jitter_is_seeded_photometric_only(caches: CameraCaches) -> None:
    plain = MapDataset(caches.nus_cache, cameras=CameraConfig())
    jitter = MapDataset(caches.nus_cache, cameras=CameraConfig(colour_jitter=0.4, seed=1))
    again = MapDataset(caches.nus_cache, cameras=CameraConfig(colour_jitter=0.4, seed=1))
    other = MapDataset(caches.nus_cache, cameras=CameraConfig(colour_jitter=0.4, seed=2))
    a, b, c, d = (ds[0].cameras for ds in (plain, jitter, again, other))
    assert np.array_equal(b.images, c.images)
    assert not np.array_equal(a.images, b.images) and not np.array_equal(b.images, d.images)
    for key in ("cam_intrinsics", "cam2ego", "ego2img"):
        assert np.array_equal(getattr(a, key), getattr(b, key))
    jitter.set_epoch(1)
    assert not np.array_equal(jitter[0].cameras.images, b.images)


def test_colour_jitter_draws_stay_in_range() -> None:
    image = np.full((8, 8, 3), 100, np.uint8)
    out = colour_jitter(image, 0.2, jitter_rng(0, 0, "s", 0))
    assert 100 * 0.8 - 1 <= out.mean() <= 100 * 1.2 + 1
    assert np.array_equal(colour_jitter(image, 0.0, jitter_rng(0, 0, "s", 0)), image)


# --- geometry ---------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    st.integers(64, 4000),
    st.integers(64, 4000),
    st.floats(0.05, 1.0),
    st.floats(-2000, 6000),
    st.floats(-2000, 6000),
)
def test_resized_intrinsics_follow_the_pixel_centres(w, h, scale, u, v) -> None:
    """A point at native pixel (u, v) lands at s·u + (s - 1)/2 of the resized image: pixel k of
    the resized image covers native pixels [k/s - 0.5 ... (k + 1)/s - 0.5]."""
    k = np.array([[1200.0, 0, 0.45 * w], [0, 1200.0, 0.55 * h], [0, 0, 1]])
    new = (max(1, round(w * scale)), max(1, round(h * scale)))
    ray = np.linalg.solve(k, [u, v, 1.0])
    resized = resize_intrinsics(k, (w, h), new) @ ray
    sx, sy = new[0] / w, new[1] / h
    assert resized[0] / resized[2] == pytest.approx(sx * u + (sx - 1) / 2, abs=1e-6)
    assert resized[1] / resized[2] == pytest.approx(sy * v + (sy - 1) / 2, abs=1e-6)
    # Pixel-centre consistency: native pixel centre 0 of a 1/s block lands on -0.5 + s/2.
    assert (sx * (-0.5) + (sx - 1) / 2) == pytest.approx(-0.5, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-3.2, 3.2), min_size=3, max_size=3),
    st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
)
def test_inverse_rigid_inverts(angles, translation) -> None:
    from scipy.spatial.transform import Rotation

    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_euler("zyx", angles).as_matrix()
    matrix[:3, 3] = translation
    np.testing.assert_allclose(inverse_rigid(matrix) @ matrix, np.eye(4), atol=1e-9)


@pytest.mark.parametrize(
    "size, target, factor",
    [
        ((1600, 900), (800, 450), 2),
        ((1600, 900), (400, 225), 4),
        ((2048, 1550), (614, 465), 2),
        ((1600, 900), (1600, 900), 1),
        ((320, 180), (160, 90), 2),
        ((321, 181), (161, 91), 2),
        ((1600, 900), (100, 56), 8),
    ],
)
def test_reduced_decoding_never_goes_below_the_target(size, target, factor) -> None:
    assert reduction_factor(size, target) == factor


def test_dataset_root_is_metadata_not_identity(tmp_path: Path) -> None:
    """A resume from another root is accepted (the root is no part of the cache's identity)
    and records the new root; a writer given none keeps the recorded one."""
    from mapdata.cache.writer import CacheWriter
    from mapdata.types import GTConfig

    config, out = GTConfig(), tmp_path / "cache"
    for root in (tmp_path / "a", tmp_path / "b", None):
        with CacheWriter(out, config, "nuscenes", "val", dataset_root=root):
            pass
        recorded = json.loads((out / "manifest.json").read_text())["dataset_root"]
        assert recorded == str((tmp_path / ("a" if root == tmp_path / "a" else "b")).resolve())
