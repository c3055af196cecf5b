"""The synthetic nuScenes writer's lidar sweeps and CAN bus expansion, as the devkit reads them.

Both lie on the scene's drive and leave the key frames (and so the GT) as they were.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.nuscenes import NuScenes

from mapdata.synthetic.nuscenes import write_nuscenes
from mapdata.synthetic.nuscenes_sweeps import SWEEPS_PER_INTERVAL

KWARGS = {"num_scenes": 2, "samples_per_scene": 4, "seed": 7, "mask_resolution": None}


@pytest.fixture(scope="module")
def roots(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("motion")
    write_nuscenes(base / "plain", lidar_sweeps=False, can_bus=False, **KWARGS)
    write_nuscenes(base / "full", **KWARGS)
    return base / "plain", base / "full"


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_sweeps_and_can_bus_leave_every_key_frame_record_as_it_was(roots) -> None:
    plain, full = roots
    before, after = _files(plain), _files(full)
    added = set(after) - set(before)
    assert set(before) <= set(after)
    assert added and all(n.startswith(("sweeps/LIDAR_TOP/", "can_bus/")) for n in added)
    changed = {n for n in before if before[n] != after[n]}
    assert changed == {"v1.0-mini/sample_data.json", "v1.0-mini/ego_pose.json"}
    for table in ("sample_data", "ego_pose"):
        old = json.loads(before[f"v1.0-mini/{table}.json"])
        new = json.loads(after[f"v1.0-mini/{table}.json"])
        assert len(new) == len(old) + 2 * 3 * SWEEPS_PER_INTERVAL  # 2 scenes, 3 intervals
        for a, b in zip(old, new[: len(old)], strict=True):  # only the links to sweeps moved
            assert {k: v for k, v in a.items() if k not in ("prev", "next")} == {
                k: v for k, v in b.items() if k not in ("prev", "next")
            }


def test_the_devkit_walks_ten_lidar_sweeps_back_along_the_drive(roots) -> None:
    nusc = NuScenes(version="v1.0-mini", dataroot=str(roots[1]), verbose=False)
    for scene in nusc.scene:
        token = nusc.get("sample", scene["first_sample_token"])["next"]
        sample = nusc.get("sample", token)  # the second key frame
        key = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        chain = [key]
        while chain[-1]["prev"]:
            chain.append(nusc.get("sample_data", chain[-1]["prev"]))
        assert [r["is_key_frame"] for r in chain] == [True] + [False] * SWEEPS_PER_INTERVAL + [True]
        assert all(r["filename"].startswith("sweeps/LIDAR_TOP/") for r in chain[1:-1])
        stamps = [r["timestamp"] for r in chain]
        assert all(a > b for a, b in itertools.pairwise(stamps))
        assert np.allclose(np.diff(stamps), -50_000, atol=1_000)  # 20 Hz
        xy = np.array([nusc.get("ego_pose", r["ego_pose_token"])["translation"][:2] for r in chain])
        steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        assert np.all(steps < 0.6) and np.all(steps > 0.1)  # 4-10 m/s over 50 ms


def test_can_bus_pose_messages_follow_the_drive_at_50_hz(roots) -> None:
    nusc = NuScenes(version="v1.0-mini", dataroot=str(roots[1]), verbose=False)
    bus = NuScenesCanBus(dataroot=str(roots[1]))
    for scene in nusc.scene:
        messages = bus.get_messages(scene["name"], "pose")
        assert list(messages[0]) == ["accel", "orientation", "pos", "rotation_rate", "utime", "vel"]
        utimes = np.array([m["utime"] for m in messages])
        assert np.all(np.diff(utimes) == 20_000)
        first = nusc.get("sample", scene["first_sample_token"])
        assert first["timestamp"] < utimes[0] < first["timestamp"] + 20_000
        speeds = np.array([m["vel"][0] for m in messages])
        assert np.all((speeds > 3.9) & (speeds < 10.1))
        token = first["next"]
        while token:
            sample = nusc.get("sample", token)
            lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
            pose = nusc.get("ego_pose", lidar["ego_pose_token"])
            k = int(np.argmin(np.abs(utimes - lidar["timestamp"])))
            gap = abs(int(utimes[k]) - lidar["timestamp"]) / 1e6
            distance = np.linalg.norm(np.subtract(messages[k]["pos"][:2], pose["translation"][:2]))
            assert distance <= speeds[k] * gap + 1e-6
            token = sample["next"]
