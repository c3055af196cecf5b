"""Pose conversions of the info-pickle export: rigid inverses and (w, x, y, z) quaternions."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rigid_inverse(matrices: np.ndarray) -> np.ndarray:
    """[..., 4, 4] inverses of rigid transforms: (R^T, -R^T t), exact for rotations."""
    inverse = np.zeros_like(matrices)
    rotation_t = np.swapaxes(matrices[..., :3, :3], -1, -2)
    inverse[..., :3, :3] = rotation_t
    inverse[..., :3, 3] = -(rotation_t @ matrices[..., :3, 3:4])[..., 0]
    inverse[..., 3, 3] = 1.0
    return inverse


def quaternions_wxyz(matrices: np.ndarray) -> np.ndarray:
    """[..., 4] unit quaternions (w, x, y, z; w >= 0) of the rotations of [..., 4, 4]
    transforms, the convention of nuScenes' tables (q and -q are the same rotation)."""
    shape = matrices.shape[:-2]
    flat = matrices[..., :3, :3].reshape(-1, 3, 3)
    if not len(flat):
        return np.zeros((*shape, 4))
    quats = Rotation.from_matrix(flat).as_quat(scalar_first=True)
    quats[quats[:, 0] < 0] *= -1.0
    return quats.reshape(*shape, 4)
