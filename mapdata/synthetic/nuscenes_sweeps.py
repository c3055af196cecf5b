"""LIDAR_TOP sweeps of a synthetic nuScenes dataset: the 20 Hz non-key-frame sample_data.

Real nuScenes records the top lidar at 20 Hz and keys every 10th sweep as a sample; the
baseline's info pickle lists up to 10 previous sweeps per sample (`sweeps`). Here the 9 sweeps
between two key frames of a scene lie on the scene's drive, evenly spaced in time, and are
chained into the key frames' prev/next links. Tokens and pose noise come from their own random
streams and the records are appended after the key frames', so every key-frame record keeps its
values (only its `prev` / `next` now point at the neighbouring sweeps): the GT is unchanged.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from mapdata.synthetic.nuscenes_drive import Drive, quaternion_from_matrix, rotation
from mapdata.synthetic.nuscenes_map import TokenSource

SWEEPS_PER_INTERVAL = 9  # 20 Hz lidar, 2 Hz key frames


def _link(first: dict[str, Any], second: dict[str, Any]) -> None:
    first["next"], second["prev"] = second["token"], first["token"]


def write_lidar_sweeps(
    tables: dict[str, list[dict[str, Any]]], drives: list[Drive], seed: int
) -> None:
    """Append the sweeps between consecutive key frames of every drive to `tables`."""
    tokens = TokenSource(np.random.default_rng([seed, 5]))
    rng = np.random.default_rng([seed, 6])
    for drive in drives:
        keys = drive.key_lidar_records
        for before, after in itertools.pairwise(keys):
            previous = before
            span = after["timestamp"] - before["timestamp"]
            for j in range(1, SWEEPS_PER_INTERVAL + 1):
                stamp = before["timestamp"] + span * j // (SWEEPS_PER_INTERVAL + 1)
                xy, yaw = drive.pose(stamp)
                pitch, roll = rng.uniform(-0.015, 0.015, 2)
                pose_token, data_token = tokens(), tokens()
                tables["ego_pose"].append(
                    {
                        "token": pose_token,
                        "timestamp": stamp,
                        "rotation": quaternion_from_matrix(rotation(yaw, pitch, roll)),
                        "translation": [float(xy[0]), float(xy[1]), 0.0],
                    }
                )
                record = {
                    "token": data_token,
                    "sample_token": after["sample_token"],
                    "ego_pose_token": pose_token,
                    "calibrated_sensor_token": drive.lidar_calibration,
                    "timestamp": stamp,
                    "fileformat": "pcd",
                    "is_key_frame": False,
                    "height": 0,
                    "width": 0,
                    "filename": f"sweeps/LIDAR_TOP/{drive.logfile}__LIDAR_TOP__{stamp}.pcd.bin",
                    "prev": "",
                    "next": "",
                }
                _link(previous, record)
                tables["sample_data"].append(record)
                previous = record
            _link(previous, after)
