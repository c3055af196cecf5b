"""The CAN bus expansion of a synthetic nuScenes dataset: `can_bus/<scene>_pose.json`.

nuscenes-devkit's `NuScenesCanBus(dataroot).get_messages(scene_name, "pose")` reads these: a
list of pose messages at 50 Hz (keys in the real files' order: accel, orientation, pos,
rotation_rate, utime, vel), `pos` / `orientation` in the global frame along the scene's drive
(the key frames' ego poses lie on it), `vel`, `accel`, `rotation_rate` in the ego frame by
finite differences. As in the real expansion the stream starts a few milliseconds after the
scene's first key frame, and the scenes the devkit lists as having no CAN bus data get no file.
The tables and maps are untouched.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mapdata.synthetic.nuscenes_drive import Drive, quaternion_from_matrix, rotation

POSE_PERIOD_US = 20_000  # 50 Hz
FIRST_MESSAGE_DELAY_US = 5_000  # after the scene's first key frame (which is jittered by < 2 ms)
TAIL_US = 500_000  # messages continue past the last key frame


def _without_can_bus(folder: Path) -> frozenset[int]:
    """Scene numbers the devkit knows to have no CAN bus data (its `can_blacklist`)."""
    from nuscenes.can_bus.can_bus_api import NuScenesCanBus

    return frozenset(NuScenesCanBus(dataroot=str(folder.parent)).can_blacklist)


def pose_messages(drive: Drive) -> list[dict[str, object]]:
    """The drive's 50 Hz pose messages, from just after its first key frame to past its last."""
    keys = drive.key_lidar_records
    first = keys[0]["timestamp"] + FIRST_MESSAGE_DELAY_US
    utimes = np.arange(first, keys[-1]["timestamp"] + TAIL_US, POSE_PERIOD_US, dtype=np.int64)
    poses = [drive.pose(int(t)) for t in utimes]
    xy = np.array([p[0] for p in poses])
    yaw = np.unwrap([p[1] for p in poses])
    seconds = (utimes - utimes[0]) / 1e6
    world_velocity = np.gradient(xy, seconds, axis=0)
    cos, sin = np.cos(yaw), np.sin(yaw)
    forward = cos * world_velocity[:, 0] + sin * world_velocity[:, 1]
    left = -sin * world_velocity[:, 0] + cos * world_velocity[:, 1]
    velocity = np.stack([forward, left, np.zeros_like(forward)], axis=1)
    accel = np.gradient(velocity, seconds, axis=0)
    yaw_rate = np.gradient(yaw, seconds)
    return [
        {
            "accel": [float(v) for v in accel[i]],
            "orientation": quaternion_from_matrix(rotation(float(yaw[i]))),
            "pos": [float(xy[i, 0]), float(xy[i, 1]), 0.0],
            "rotation_rate": [0.0, 0.0, float(yaw_rate[i])],
            "utime": int(utimes[i]),
            "vel": [float(v) for v in velocity[i]],
        }
        for i in range(len(utimes))
    ]


def write_can_bus(folder: Path, drive: Drive) -> Path | None:
    """Write `folder/<scene>_pose.json` for `drive` (None for a scene the devkit lists as
    having no CAN bus data); `folder` is the dataset's `can_bus` directory."""
    folder.mkdir(parents=True, exist_ok=True)
    if int(drive.scene_name[-4:]) in _without_can_bus(folder):
        return None
    path = folder / f"{drive.scene_name}_pose.json"
    path.write_text(json.dumps(pose_messages(drive), separators=(",", ":")))
    return path
