"""export_maptr: the baseline's info pickle from synthetic nuScenes and AV2 caches.

The expected keys and types are written out from hustvl/MapTR maptrv2's
`tools/maptrv2/custom_nusc_map_converter.py` (`_fill_trainval_infos`, `obtain_sensor2top`,
`create_nuscenes_infos`) and `custom_av2_map_converter.py` (`get_data_from_logid`,
`create_av2_infos_mp`); the values are checked against those converters' rules transcribed
here on the devkits' own readings of the synthetic datasets.
"""

from __future__ import annotations

import os
import pickle
import pickletools
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from maptr_caches import write_av2_cache, write_nuscenes_cache
from pyquaternion import Quaternion

from mapdata.cache import MapCache
from mapdata.cli.export_maptr import main as export_main
from mapdata.compat import MapTRInstanceLines

ARRAY = np.ndarray
# (type, shape for arrays / length for lists); from the baseline converters.
NUSCENES_INFO = {
    "lidar_path": (str, None),
    "token": (str, None),
    "prev": (str, None),
    "next": (str, None),
    "can_bus": (ARRAY, (18,)),
    "frame_idx": (int, None),
    "sweeps": (list, None),
    "cams": (dict, None),
    "map_location": (str, None),
    "scene_token": (str, None),
    "lidar2ego_translation": (list, 3),
    "lidar2ego_rotation": (list, 4),
    "ego2global_translation": (list, 3),
    "ego2global_rotation": (list, 4),
    "timestamp": (int, None),
    "annotation": (dict, None),
}
NUSCENES_CAM = {
    "data_path": (str, None),
    "type": (str, None),
    "sample_data_token": (str, None),
    "sensor2ego_translation": (list, 3),
    "sensor2ego_rotation": (list, 4),
    "ego2global_translation": (list, 3),
    "ego2global_rotation": (list, 4),
    "timestamp": (int, None),
    "sensor2lidar_rotation": (ARRAY, (3, 3)),
    "sensor2lidar_translation": (ARRAY, (3,)),
    "cam_intrinsic": (ARRAY, (3, 3)),
}
NUSCENES_SWEEP = {
    "data_path": (str, None),
    "type": (str, None),
    "sample_data_token": (str, None),
    "sensor2ego_translation": (list, 3),
    "sensor2ego_rotation": (list, 4),
    "ego2global_translation": (list, 3),
    "ego2global_rotation": (list, 4),
    "timestamp": (int, None),
    "sensor2lidar_rotation": (ARRAY, (3, 3)),
    "sensor2lidar_translation": (ARRAY, (3,)),
}
NUSCENES_CAMERAS = [
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_FRONT_LEFT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_BACK_RIGHT",
]
AV2_SAMPLE = {
    "e2g_translation": (ARRAY, (3,)),
    "e2g_rotation": (ARRAY, (3, 3)),
    "cams": (dict, None),
    "lidar_path": (str, None),
    "timestamp": (str, None),
    "log_id": (str, None),
    "token": (str, None),
    "annotation": (dict, None),
    "sample_idx": (int, None),
}
AV2_CAM = {
    "img_fpath": (str, None),
    "intrinsics": (ARRAY, (3, 3)),
    "extrinsics": (ARRAY, (4, 4)),
    "e2g_translation": (ARRAY, (3,)),
    "e2g_rotation": (ARRAY, (3, 3)),
}
AV2_CAMERAS = [
    "ring_front_center",
    "ring_front_right",
    "ring_front_left",
    "ring_rear_right",
    "ring_rear_left",
    "ring_side_right",
    "ring_side_left",
]
CLASSES = ["divider", "ped_crossing", "boundary"]


def _export(cache: Path, root: Path, out: Path) -> int:
    return export_main(["--cache", str(cache), "--root", str(root), "--out", str(out)])


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("export")
    nus_cache, av2_cache = write_nuscenes_cache(base), write_av2_cache(base)
    assert _export(nus_cache, base / "nuscenes", base / "nus.pkl") == 0
    assert _export(av2_cache, base / "av2", base / "av2.pkl") == 0
    with open(base / "nus.pkl", "rb") as f:
        nus = pickle.load(f)
    with open(base / "av2.pkl", "rb") as f:
        av2 = pickle.load(f)
    return {"base": base, "nus": nus, "av2": av2, "nus_cache": nus_cache, "av2_cache": av2_cache}


def _check_types(record: dict[str, Any], table: dict[str, tuple[type, Any]], where: str) -> None:
    assert set(record) == set(table), where
    for key, (kind, shape) in table.items():
        value = record[key]
        assert type(value) is kind, f"{where}.{key}: {type(value).__name__}"
        if kind is ARRAY:
            assert value.shape == shape and value.dtype == np.float64, f"{where}.{key}"
        elif kind is list and shape is not None:
            assert len(value) == shape and all(type(v) is float for v in value), f"{where}.{key}"


def test_nuscenes_keys_and_types(exported: dict[str, Any]) -> None:
    data = exported["nus"]
    assert set(data) == {"infos", "metadata"}
    assert data["metadata"] == {"version": "v1.0-mini"}
    assert len(data["infos"]) == len(MapCache(exported["nus_cache"])) > 0
    for info in data["infos"]:
        _check_types(info, NUSCENES_INFO, info["token"])
        assert list(info["cams"]) == NUSCENES_CAMERAS  # the order the model sees the images in
        for name, cam in info["cams"].items():
            _check_types(cam, NUSCENES_CAM, f"{info['token']}.{name}")
            assert cam["type"] == name
        for k, sweep in enumerate(info["sweeps"]):
            _check_types(sweep, NUSCENES_SWEEP, f"{info['token']}.sweeps[{k}]")
            assert sweep["type"] == "lidar"
        # 9 sweeps between key frames (20 Hz), so 10 (the baseline's cap) from the third one.
        assert len(info["sweeps"]) == min(10, 10 * info["frame_idx"])
        # The CAN bus expansion's pose: x, y, then the forward speed at [13] (4-10 m/s).
        assert info["can_bus"][:2].all() and 3.9 < info["can_bus"][13] < 10.1
        assert list(info["annotation"]) == CLASSES


def test_av2_keys_and_types(exported: dict[str, Any]) -> None:
    data = exported["av2"]
    assert set(data) == {"samples"}
    assert len(data["samples"]) == len(MapCache(exported["av2_cache"])) == 8
    for sample in data["samples"]:
        _check_types(sample, AV2_SAMPLE, sample["token"])
        assert list(sample["cams"]) == AV2_CAMERAS
        for name, cam in sample["cams"].items():
            _check_types(cam, AV2_CAM, f"{sample['token']}.{name}")
        assert list(sample["annotation"]) == CLASSES
    assert [s["sample_idx"] for s in data["samples"]] == list(range(8))


def _same_rotation(ours: list[float], theirs: list[float]) -> None:
    """Equal unit quaternions up to the sign (q and -q are one rotation)."""
    q = np.array(theirs) / np.linalg.norm(theirs)
    q = q if q[0] >= 0 else -q
    np.testing.assert_allclose(ours, q, atol=1e-12)


def _baseline_sensor2lidar(sd: dict, cs: dict, pose: dict, l2e_t, l2e_r_mat, e2g_t, e2g_r_mat):
    """`obtain_sensor2top`'s formulas, transcribed (row vectors, as the baseline)."""
    l2e_r_s_mat = Quaternion(cs["rotation"]).rotation_matrix
    e2g_r_s_mat = Quaternion(pose["rotation"]).rotation_matrix
    inv = np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T
    rotation = (l2e_r_s_mat.T @ e2g_r_s_mat.T) @ inv
    translation = (np.array(cs["translation"]) @ e2g_r_s_mat.T + pose["translation"]) @ inv
    translation -= np.array(e2g_t) @ inv + np.array(l2e_t) @ np.linalg.inv(l2e_r_mat).T
    return rotation.T, translation


def test_nuscenes_values_follow_the_baseline_converter(exported: dict[str, Any]) -> None:
    from nuscenes.nuscenes import NuScenes

    root = exported["base"] / "nuscenes"
    nusc = NuScenes(version="v1.0-mini", dataroot=str(root), verbose=False)
    infos = exported["nus"]["infos"]
    for k, info in enumerate(infos):
        sample = nusc.get("sample", info["token"])
        lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        cs = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", lidar["ego_pose_token"])
        assert info["lidar_path"] == str(nusc.get_sample_data_path(lidar["token"]))
        assert (info["prev"], info["next"]) == (sample["prev"], sample["next"])
        assert info["scene_token"] == sample["scene_token"]
        scene = nusc.get("scene", sample["scene_token"])
        assert info["map_location"] == nusc.get("log", scene["log_token"])["location"]
        assert info["timestamp"] == sample["timestamp"]
        # The baseline's counter: 0 at a scene's first sample (samples in scene order).
        assert info["frame_idx"] == (
            0 if k == 0 or infos[k - 1]["next"] == "" else infos[k - 1]["frame_idx"] + 1
        )
        np.testing.assert_allclose(info["lidar2ego_translation"], cs["translation"], atol=1e-12)
        _same_rotation(info["lidar2ego_rotation"], cs["rotation"])
        np.testing.assert_allclose(info["ego2global_translation"], pose["translation"], atol=1e-9)
        _same_rotation(info["ego2global_rotation"], pose["rotation"])
        l2e_r_mat = Quaternion(cs["rotation"]).rotation_matrix
        e2g_r_mat = Quaternion(pose["rotation"]).rotation_matrix
        for name, cam in info["cams"].items():
            sd = nusc.get("sample_data", sample["data"][name])
            cam_cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
            cam_pose = nusc.get("ego_pose", sd["ego_pose_token"])
            assert cam["data_path"] == str(nusc.get_sample_data_path(sd["token"]))
            assert cam["sample_data_token"] == sd["token"]
            assert cam["timestamp"] == sd["timestamp"]
            np.testing.assert_allclose(cam["sensor2ego_translation"], cam_cs["translation"])
            _same_rotation(cam["sensor2ego_rotation"], cam_cs["rotation"])
            np.testing.assert_allclose(cam["ego2global_translation"], cam_pose["translation"])
            _same_rotation(cam["ego2global_rotation"], cam_pose["rotation"])
            assert np.array_equal(cam["cam_intrinsic"], np.array(cam_cs["camera_intrinsic"]))
            rotation, translation = _baseline_sensor2lidar(
                sd, cam_cs, cam_pose, cs["translation"], l2e_r_mat, pose["translation"], e2g_r_mat
            )
            np.testing.assert_allclose(cam["sensor2lidar_rotation"], rotation, atol=1e-9)
            np.testing.assert_allclose(cam["sensor2lidar_translation"], translation, atol=1e-6)


def _baseline_can_bus(nusc, bus, sample: dict) -> np.ndarray:
    """`_get_can_bus_info`, transcribed: the walk stops at the first message after the sample;
    pos and orientation from the last one before, the other values from where it stopped."""
    name = nusc.get("scene", sample["scene_token"])["name"]
    try:
        messages = bus.get_messages(name, "pose")
    except Exception:
        return np.zeros(18)
    last = messages[0]
    for message in messages:
        if message["utime"] > sample["timestamp"]:
            break
        last = message
    last.pop("utime")
    values = [*last.pop("pos"), *last.pop("orientation")]
    for key in last:
        values.extend(message[key])
    return np.array([*values, 0.0, 0.0])


def test_nuscenes_can_bus_and_sweeps_follow_the_baseline_converter(
    exported: dict[str, Any],
) -> None:
    from nuscenes.can_bus.can_bus_api import NuScenesCanBus
    from nuscenes.nuscenes import NuScenes

    root = exported["base"] / "nuscenes"
    nusc = NuScenes(version="v1.0-mini", dataroot=str(root), verbose=False)
    bus = NuScenesCanBus(dataroot=str(root))
    for info in exported["nus"]["infos"]:
        sample = nusc.get("sample", info["token"])
        assert np.array_equal(info["can_bus"], _baseline_can_bus(nusc, bus, sample))
        lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        cs = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", lidar["ego_pose_token"])
        l2e_r_mat = Quaternion(cs["rotation"]).rotation_matrix
        e2g_r_mat = Quaternion(pose["rotation"]).rotation_matrix
        expected, record = [], lidar
        while len(expected) < 10 and record["prev"]:
            expected.append(record["prev"])
            record = nusc.get("sample_data", record["prev"])
        assert [s["sample_data_token"] for s in info["sweeps"]] == expected
        for sweep in info["sweeps"]:
            sd = nusc.get("sample_data", sweep["sample_data_token"])
            sweep_cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
            sweep_pose = nusc.get("ego_pose", sd["ego_pose_token"])
            assert sweep["data_path"] == str(nusc.get_sample_data_path(sd["token"]))
            assert sweep["timestamp"] == sd["timestamp"]
            assert sweep["sensor2ego_translation"] == sweep_cs["translation"]
            assert sweep["sensor2ego_rotation"] == sweep_cs["rotation"]
            assert sweep["ego2global_translation"] == sweep_pose["translation"]
            assert sweep["ego2global_rotation"] == sweep_pose["rotation"]
            rotation, translation = _baseline_sensor2lidar(
                sd, sweep_cs, sweep_pose, cs["translation"], l2e_r_mat, pose["translation"],
                e2g_r_mat,
            )  # fmt: skip
            np.testing.assert_allclose(sweep["sensor2lidar_rotation"], rotation, atol=1e-9)
            np.testing.assert_allclose(sweep["sensor2lidar_translation"], translation, atol=1e-6)


def test_av2_values_follow_the_baseline_converter(exported: dict[str, Any]) -> None:
    from av2.datasets.sensor.av2_sensor_dataloader import AV2SensorDataLoader
    from av2.utils.io import read_city_SE3_ego

    split = exported["base"] / "av2" / "val"
    loader = AV2SensorDataLoader(split, split)
    by_token = {s["token"]: s for s in exported["av2"]["samples"]}
    expected_tokens = []
    for log_id in sorted(loader.get_log_ids()):
        poses = read_city_SE3_ego(split / log_id)
        for ts in loader._sdb.per_log_lidar_timestamps_index[log_id].tolist():
            token = f"{log_id}_{ts}"
            expected_tokens.append(token)
            sample = by_token[token]
            assert (sample["log_id"], sample["timestamp"]) == (log_id, str(ts))
            assert sample["lidar_path"] == str(loader.get_closest_lidar_fpath(log_id, ts))
            # The baseline reads the poses at the sweep's and each image's exact timestamp
            # (`get_city_SE3_ego`), as the synthetic logs have them (like real ones).
            city_se3_ego = poses[ts]
            assert np.array_equal(sample["e2g_translation"], city_se3_ego.translation)
            assert np.array_equal(sample["e2g_rotation"], city_se3_ego.rotation)
            for name, cam in sample["cams"].items():
                path = loader.get_closest_img_fpath(log_id, name, ts)
                assert cam["img_fpath"] == str(path)
                pinhole = loader.get_log_pinhole_camera(log_id, name)
                np.testing.assert_allclose(cam["intrinsics"], pinhole.intrinsics.K)
                np.testing.assert_allclose(cam["extrinsics"], pinhole.extrinsics, atol=1e-12)
                image_pose = poses[int(path.stem)]
                assert np.array_equal(cam["e2g_rotation"], image_pose.rotation)
                assert np.array_equal(cam["e2g_translation"], image_pose.translation)
    assert [s["token"] for s in exported["av2"]["samples"]] == expected_tokens


@pytest.mark.parametrize("name", ["nus", "av2"])
def test_annotation_is_the_cache_gt_in_maptr_axes(exported: dict[str, Any], name: str) -> None:
    cache = MapCache(exported[f"{name}_cache"])
    records = exported[name]["infos" if name == "nus" else "samples"]
    assert sum(len(lines) for r in records for lines in r["annotation"].values()) > 0
    for record in records:
        sample_id = record["token"] if name == "nus" else record["token"].replace("_", "/", 1)
        sample = cache.get(sample_id)
        for class_id, class_name in enumerate(CLASSES):
            want = []
            for row in np.flatnonzero(sample.instance_class == class_id):
                v = sample.instance_polyline[row].astype(np.float64)
                want.append(np.stack([-v[:, 1], v[:, 0]], 1) if name == "nus" else v)
            got = record["annotation"][class_name]
            assert len(got) == len(want)
            for a, b in zip(got, want, strict=True):
                assert a.dtype == np.float64 and np.array_equal(a, b)
        # The baseline's dataset builds its GT as LineString(np.array(instance)) per class in
        # map_classes order: the same lines as our GT object built from the cache.
        lines = MapTRInstanceLines.from_sample(sample, cache.config)
        theirs = [a for class_name in CLASSES for a in record["annotation"][class_name]]
        assert len(theirs) == len(lines.instance_list)
        for a, line in zip(theirs, lines.instance_list, strict=True):
            assert np.array_equal(a, np.asarray(line.coords))


def test_pickle_loads_in_a_bare_interpreter_and_names_only_numpy_ndarray(
    exported: dict[str, Any],
) -> None:
    for name in ("nus", "av2"):
        path = exported["base"] / f"{name}.pkl"
        names = {
            arg for op, arg, _ in pickletools.genops(path.read_bytes()) if isinstance(arg, str)
        }
        assert not any(n.startswith("numpy.") or n == "mapdata" for n in names), names
        assert "_reconstruct" not in names  # numpy 2's reduction, which numpy 1.x cannot load
        code = (
            "import pickle, sys; d = pickle.load(open(sys.argv[1], 'rb')); "
            "r = (d.get('infos') or d['samples'])[0]; r['can_bus' if 'can_bus' in r else "
            "'e2g_translation'][0] = 1.0; print(len(d.get('infos') or d['samples']))"
        )
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        done = subprocess.run(
            [sys.executable, "-c", code, str(path)],
            capture_output=True,
            text=True,
            env=env,
            cwd="/",
        )
        assert done.returncode == 0, done.stderr
        assert int(done.stdout) == len(exported[name]["infos" if name == "nus" else "samples"])
