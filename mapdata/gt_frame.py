"""The GT frame of a sample as a 4 × 4 transform from the global (city) frame.

For the readers that move GT between frames (`mapdata.cache.history`). Which kind of frame a
dataset's converter builds its GT in is its profile's `gt_pose`: "se3" (AV2 moves every map
vertex with the full SE(3) inverse of city_from_ego, docs/av2.md, so its GT frame is the ego
frame itself) or "yaw" (nuScenes draws its 2D map in the yaw-only `Frame` of the ego, or of
the lidar with x along the lidar's y axis when `origin="lidar"`, docs/core.md, z untouched).
"""

from __future__ import annotations

import math

import numpy as np

from mapdata.geometry import Frame

GT_POSES = ("se3", "yaw")


def gt_from_global(
    ego2global: np.ndarray, lidar2ego: np.ndarray, *, gt_pose: str, origin: str
) -> np.ndarray:
    """float64 [4, 4] taking global coordinates into the sample's GT frame (`gt_pose` from the
    dataset's profile, `origin` from the cache's config; ValueError for an "se3" frame with
    origin lidar, which no converter builds)."""
    if gt_pose not in GT_POSES:
        raise ValueError(f"gt_pose must be one of {GT_POSES}, got {gt_pose!r}")
    pose = np.asarray(ego2global, np.float64).reshape(4, 4)
    inverse = np.eye(4)
    if gt_pose == "se3":
        if origin != "ego":
            raise ValueError(f"an se3 GT frame is the ego frame, not origin={origin!r}")
        rotation_t = pose[:3, :3].T
        inverse[:3, :3] = rotation_t
        inverse[:3, 3] = -rotation_t @ pose[:3, 3]
        return inverse
    frame = Frame.from_pose(pose, origin, np.asarray(lidar2ego, np.float64).reshape(4, 4))
    c, s = math.cos(frame.heading), math.sin(frame.heading)
    rotation_t = np.array([[c, s], [-s, c]])
    inverse[:2, :2] = rotation_t
    inverse[:2, 3] = -rotation_t @ np.asarray(frame.center_xy)
    return inverse


def current_from_previous(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """[..., 4, 4] taking a previous frame's GT coordinates into the current frame's, from both
    frames' rigid `gt_from_global` [..., 4, 4] (the previous one inverted as R^T, -R^T t)."""
    previous = np.asarray(previous, np.float64)
    rotation_t = np.swapaxes(previous[..., :3, :3], -1, -2)
    inverse = np.zeros_like(previous)
    inverse[..., :3, :3] = rotation_t
    inverse[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation_t, previous[..., :3, 3])
    inverse[..., 3, 3] = 1.0
    return np.asarray(current, np.float64) @ inverse


def move_points(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """float64 [..., 3] points moved by a rigid [4, 4] transform."""
    xyz = np.asarray(points, np.float64)
    matrix = np.asarray(transform, np.float64)
    return xyz @ matrix[:3, :3].T + matrix[:3, 3]
