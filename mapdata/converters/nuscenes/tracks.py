"""The drives of nuScenes scenes as the splits see them: the ego position of each key frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mapdata.converters.nuscenes.records import LIDAR, SceneRecords, read_scenes
from mapdata.converters.nuscenes.tables import official_split_lists
from mapdata.errors import InputError
from mapdata.splits.tracks import Track


def _yaw(rotation_wxyz: np.ndarray) -> np.ndarray:
    """Heading (radians) of scalar-first quaternions [N, 4]."""
    w, x, y, z = rotation_wxyz.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def tracks_of(records: dict[str, SceneRecords]) -> list[Track]:
    """One track per scene, in scene-name order: the ego pose of each key frame's LIDAR_TOP
    sample_data (the sample's own pose), in chain order."""
    tracks = []
    for scene in sorted(records.values(), key=lambda s: s.scene["name"]):
        xy, rotation = [], []
        token = scene.scene["first_sample_token"]
        while token:
            sample = scene.get("sample", token)
            data = scene.get("sample_data", sample["data"][LIDAR])
            pose = scene.get("ego_pose", data["ego_pose_token"])
            xy.append(pose["translation"][:2])
            rotation.append(pose["rotation"])
            token = sample["next"]
        rotations = np.asarray(rotation, dtype=np.float64).reshape(-1, 4)
        tracks.append(
            Track(
                scene.scene["name"], scene.location, np.asarray(xy).reshape(-1, 2), _yaw(rotations)
            )
        )
    return tracks


def scene_tracks(root: str, version: str) -> list[Track]:
    """`tracks_of` every scene of the version's tables; InputError for a scene whose records
    point at a missing token."""
    scenes = read_scenes(root, version)
    try:
        return tracks_of(scenes)
    except KeyError as error:
        path = Path(root) / version
        raise InputError(path, None, f"a record refers to a missing token {error}") from None


def official_splits(version: str) -> dict[str, tuple[str, ...]]:
    """The devkit's scene lists of the splits a table version holds (read without importing
    the devkit: `tables.official_split_lists`)."""
    scenes = official_split_lists()
    kind = version.rsplit("-", 1)[-1]
    names = {"trainval": ("train", "val"), "mini": ("mini_train", "mini_val"), "test": ("test",)}
    return {split: tuple(scenes[split]) for split in names.get(kind, ())}


def split_source(root: str, version: str | None) -> tuple[list[Track], dict[str, tuple[str, ...]]]:
    """Every scene's track in the version's tables and the official splits of that version."""
    if not version:
        raise ValueError("nuScenes needs --version (e.g. v1.0-trainval)")
    return scene_tracks(str(root), version), official_splits(version)
