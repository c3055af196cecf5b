"""The trainer's camera inputs (`mapdata.mapgr.camera_inputs`, interim until the reader's camera
API lands): batch keys and shapes, ego2img against the nuScenes devkit's own projection chain,
the resize of the intrinsics, clear errors, and `train_mapgr --input cameras` end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pyquaternion import Quaternion

from mapdata.cache.reader import MapCache
from mapdata.cli import prepare_nuscenes, train_mapgr
from mapdata.errors import InputError
from mapdata.mapgr.camera_inputs import CameraInputs, global_from_gt, resize_intrinsics
from mapdata.mapgr.data import CacheData
from mapdata.synthetic.camera_render import ImageSettings
from mapdata.synthetic.nuscenes import write_nuscenes


@pytest.fixture(scope="module")
def nus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A synthetic nuScenes with 80 x 45 cameras: its root and mini_train / mini_val caches."""
    work = tmp_path_factory.mktemp("nus-cam")
    root = work / "nuscenes"
    write_nuscenes(root, num_scenes=8, samples_per_scene=2, images=ImageSettings(scale=0.05))
    caches = []
    for split in ("mini_train", "mini_val"):
        cache = work / split
        argv = ["--root", str(root), "--version", "v1.0-mini", "--split", split]
        argv += ["--out", str(cache), "--workers", "1"]
        assert prepare_nuscenes.main(argv) == 0
        caches.append(cache)
    return root, caches[0], caches[1]


def test_batch_carries_images_and_calibration(nus: tuple[Path, Path, Path]) -> None:
    root, train, _ = nus
    data = CacheData(train, cameras=CameraInputs(str(root), 0.5))
    batch = data.batch([0, 1])
    assert (
        batch["images"].shape == (2, 6, 3, 22, 40) and str(batch["images"].dtype) == "torch.uint8"
    )
    assert batch["ego2img"].shape == (2, 6, 4, 4)
    # nuScenes with the lidar origin: the ground lies about the lidar's height below the frame.
    assert -2.2 < float(batch["ground_z"][0]) < -1.5


def test_ego2img_matches_the_devkit_chain(nus: tuple[Path, Path, Path]) -> None:
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.geometry_utils import view_points

    root, train, _ = nus
    nusc = NuScenes(version="v1.0-mini", dataroot=str(root), verbose=False)
    data = CacheData(train, cameras=CameraInputs(str(root)))
    batch = data.batch([3])
    sample = MapCache(train)[3]
    pose = global_from_gt(sample, "lidar")
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-30, 30, (50, 2)), rng.uniform(-2, 0, 50), np.ones(50)]
    world = (pose @ points.T)[:3]
    checked = 0
    for index, camera in enumerate(sample.cameras):
        record = nusc.get("sample_data", camera.token)
        calibration = nusc.get("calibrated_sensor", record["calibrated_sensor_token"])
        ego_pose = nusc.get("ego_pose", record["ego_pose_token"])
        xyz = Quaternion(ego_pose["rotation"]).inverse.rotation_matrix @ (
            world - np.array(ego_pose["translation"])[:, None]
        )
        xyz = Quaternion(calibration["rotation"]).inverse.rotation_matrix @ (
            xyz - np.array(calibration["translation"])[:, None]
        )
        keep = xyz[2] > 1.0
        expected = view_points(xyz[:, keep], np.array(calibration["camera_intrinsic"]), True)
        ours = batch["ego2img"][0, index].double().numpy() @ points[keep].T
        np.testing.assert_allclose(ours[:2] / ours[2], expected[:2], atol=0.05)
        checked += int(keep.sum())
    assert checked > 50


def test_resized_intrinsics_keep_pixel_centres() -> None:
    intrinsics = np.array([[100.0, 0, 40], [0, 100.0, 30], [0, 0, 1]])
    resized = resize_intrinsics(intrinsics, 0.25, 0.25)
    uv = intrinsics @ np.array([0.3, -0.2, 1.0])
    uv_small = resized @ np.array([0.3, -0.2, 1.0])
    # Pixel u of the full image lies at (u + 0.5) r - 0.5 in the image resized by r.
    np.testing.assert_allclose(uv_small[:2], (uv[:2] + 0.5) * 0.25 - 0.5)


def test_missing_image_and_missing_root_are_named(
    nus: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    _, train, _ = nus
    with pytest.raises(InputError, match="camera image missing or unreadable"):
        CacheData(train, cameras=CameraInputs(str(tmp_path))).batch([0])
    with pytest.raises(InputError, match="--camera-root"):
        CacheData(train, cameras=CameraInputs(""))


def test_train_mapgr_from_cameras(nus: tuple[Path, Path, Path], tmp_path: Path) -> None:
    root, train, val = nus
    common = ["--data", str(train), "--val-data", str(val), "--preset", "cpu-small"]
    common += ["--steps", "2", "--batch-size", "2", "--threads", "1", "--quiet"]
    args = [*common, "--out", str(tmp_path / "run"), "--input", "cameras"]
    assert train_mapgr.main([*args, "--camera-root", str(root), "--image-scale", "1"]) == 0
    assert (tmp_path / "run" / "predictions" / "step_0000002.parquet").is_file()
    # A cache whose manifest records no dataset root, without --camera-root: exit 2.
    assert train_mapgr.main([*common, "--out", str(tmp_path / "b"), "--input", "cameras"]) == 2
