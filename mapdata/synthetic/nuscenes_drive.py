"""The ego's drive through a synthetic nuScenes scene: poses along a route at a constant speed.

Shared by the key-frame tables (`nuscenes.py`), the lidar sweeps between them
(`nuscenes_sweeps.py`) and the CAN bus expansion (`nuscenes_can_bus.py`), so all three lie on
one trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def quaternion_from_matrix(r: np.ndarray) -> list[float]:
    """[w, x, y, z] of a proper rotation matrix (nuScenes' quaternion convention)."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return [w, x, y, z]


def rotation(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cy, sy, cp, sp, cr, sr = (
        math.cos(yaw),
        math.sin(yaw),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(roll),
        math.sin(roll),
    )
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def pose_along(route: np.ndarray, distance: float) -> tuple[np.ndarray, float]:
    """(x, y) and heading `distance` metres along `route` [K, 2] (held 1 m before its end)."""
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    distance = min(distance, cum[-1] - 1.0)
    x = np.interp([distance, distance + 1.0], cum, route[:, 0])
    y = np.interp([distance, distance + 1.0], cum, route[:, 1])
    return np.array([x[0], y[0]]), math.atan2(y[1] - y[0], x[1] - x[0])


@dataclass(frozen=True)
class Drive:
    """One scene's drive: its route, speed and start time, and the key-frame LIDAR_TOP
    sample_data records written for it (in time order; the sweeps link into them)."""

    scene_name: str
    logfile: str
    route: np.ndarray
    speed: float
    start_us: int
    lidar_calibration: str
    key_lidar_records: list[dict[str, Any]] = field(default_factory=list)

    def pose(self, stamp_us: int) -> tuple[np.ndarray, float]:
        """(x, y) and heading of the ego at `stamp_us`."""
        return pose_along(self.route, self.speed * (stamp_us - self.start_us) / 1e6)
