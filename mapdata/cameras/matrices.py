"""The matrices of camera inputs: GT frame → each camera's pixels, and the ground's height.

The GT frame is the origin sensor's frame in the cache's GT axes (x forward, y left, z up):
the ego frame (`origin="ego"`), or the lidar's (`origin="lidar"`, nuScenes' LIDAR_TOP, whose
axes are x right, y forward: (x_lidar, y_lidar) = (-y_gt, x_gt), docs/gt_rules.md). A point p
of the GT frame lands in camera k at

    ego2img_k @ p = K'_k · cam_from_ego_k · ego(t_k)_from_global · global_from_ego(t) · ego_from_gt

with t the sample's time (`sample.ego2global`), t_k the image's own time (the camera's
`ego2global`, cache format 2), and K'_k the intrinsics of the returned (resized) image. That
is the baseline's `lidar2img` chain (MapTRv2's nuScenes pipeline; av2's
`project_ego_to_img_motion_compensated`) up to the axis swap and the resize.
"""

from __future__ import annotations

import numpy as np

# GT axes -> nuScenes LIDAR_TOP axes: (x_l, y_l, z_l) = (-y, x, z).
LIDAR_FROM_GT_AXES = np.array(
    [[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def inverse_rigid(matrix: np.ndarray) -> np.ndarray:
    """The inverse of rigid [..., 4, 4] transforms (R^T, -R^T t)."""
    rotation = np.swapaxes(matrix[..., :3, :3], -1, -2)
    inverse = np.zeros(matrix.shape, dtype=np.float64)
    inverse[..., :3, :3] = rotation
    inverse[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation, matrix[..., :3, 3])
    inverse[..., 3, 3] = 1.0
    return inverse


def ego_from_gt(origin: str, lidar2ego: np.ndarray) -> np.ndarray:
    """ego_from_gt 4x4 of a sample: identity for the ego origin; ego_from_lidar with the axis
    swap for the lidar origin."""
    if origin == "ego":
        return np.eye(4)
    if origin != "lidar":
        raise ValueError(f"origin must be 'ego' or 'lidar', got {origin!r}")
    return np.asarray(lidar2ego, dtype=np.float64) @ LIDAR_FROM_GT_AXES


def ground_z(origin: str, lidar2ego: np.ndarray, ego_ground_z: float) -> float:
    """The ground's z in the GT frame: the ego frame's `ego_ground_z`, seen from the origin
    sensor (for the lidar: where its z axis meets that plane, -(t_z - g) / R_zz)."""
    if origin == "ego":
        return float(ego_ground_z)
    matrix = np.asarray(lidar2ego, dtype=np.float64)
    return float((ego_ground_z - matrix[2, 3]) / matrix[2, 2])


def resize_intrinsics(
    intrinsics: np.ndarray, size: tuple[int, int], new_size: tuple[int, int]
) -> np.ndarray:
    """[..., 3, 3] intrinsics of an image of `size` (w, h) resized to `new_size`, with pixel
    centres at integer coordinates (as OpenCV's resize and libjpeg's reduced decoding place
    them): u' = s_x·u + (s_x - 1) / 2, and the same for v."""
    sx, sy = new_size[0] / size[0], new_size[1] / size[1]
    resize = np.array([[sx, 0.0, (sx - 1.0) / 2.0], [0.0, sy, (sy - 1.0) / 2.0], [0.0, 0.0, 1.0]])
    return resize @ np.asarray(intrinsics, dtype=np.float64)


def ego2img(
    intrinsics: np.ndarray,
    cam2ego: np.ndarray,
    camera_ego2global: np.ndarray,
    sample_ego2global: np.ndarray,
    gt_to_ego: np.ndarray,
) -> np.ndarray:
    """float64 [N, 4, 4] GT frame → homogeneous pixels (u·d, v·d, d, 1) of N cameras, from
    their intrinsics [N, 3, 3] (of the returned image), ego_from_camera [N, 4, 4] and
    global_from_ego at their own times [N, 4, 4]; the sample's global_from_ego and
    ego_from_gt (4x4)."""
    gt_to_global = np.asarray(sample_ego2global, dtype=np.float64) @ gt_to_ego
    cam_from_global = inverse_rigid(
        np.asarray(camera_ego2global, np.float64) @ np.asarray(cam2ego, np.float64)
    )
    view = np.zeros((len(intrinsics), 4, 4))
    view[:, :3, :3] = intrinsics
    view[:, 3, 3] = 1.0
    return view @ cam_from_global @ gt_to_global


def project(ego2img_k: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels [M, 2] and depths [M] of GT-frame points [M, 3] in one camera (4x4)."""
    homogeneous = np.c_[np.asarray(points, np.float64), np.ones(len(points))]
    image = homogeneous @ np.asarray(ego2img_k, np.float64).T
    depth = image[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return image[:, :2] / depth[:, None], depth
