"""The drives of AV2 logs as the splits see them: one position per 10 Hz tick of the poses.

Logs are found in every split folder under the root (`train/`, `val/`, `test/`) or in ROOT
itself when it is one split folder, since published split sets draw logs from all of them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mapdata.converters.av2.frames import pose_frames, read_poses
from mapdata.converters.av2.log_map import city_of, find_map_archive
from mapdata.converters.av2.logs import is_log_dir
from mapdata.errors import InputError
from mapdata.splits.tracks import Track

OFFICIAL_SPLITS: tuple[str, ...] = ("train", "val", "test")
TRACK_HZ = 10.0  # the lidar rate: one sample per sweep


def find_logs(root: Path) -> dict[str, Path]:
    """Log id -> log folder, over the split folders under ROOT (or ROOT as one split folder).

    InputError when a log id lies in two folders or when there is no log at all.
    """
    root = Path(root)
    folders = [root / s for s in OFFICIAL_SPLITS if (root / s).is_dir()] or [root]
    found: dict[str, Path] = {}
    for folder in folders:
        for path in sorted(p for p in folder.iterdir() if is_log_dir(p)):
            if path.name in found:
                raise InputError(path, path.name, f"the same log also lies in {found[path.name]}")
            found[path.name] = path
    if not found:
        raise InputError(root, None, "no AV2 log folder under this root")
    return found


def log_track(log_dir: Path) -> Track:
    """The log's samples (10 Hz ticks of its poses): city-frame positions and headings."""
    poses = read_poses(log_dir)
    frames, _ = pose_frames(log_dir.name, poses, TRACK_HZ)
    matrices = np.array([frame.city_from_ego for frame in frames]).reshape(-1, 4, 4)
    yaw = np.arctan2(matrices[:, 1, 0], matrices[:, 0, 0])
    city = city_of(find_map_archive(log_dir))
    return Track(log_dir.name, city, matrices[:, :2, 3], yaw)


def log_tracks(logs: dict[str, Path]) -> list[Track]:
    """Tracks of the given logs, in log-id order."""
    return [log_track(logs[log_id]) for log_id in sorted(logs)]


def official_splits(logs: dict[str, Path]) -> dict[str, tuple[str, ...]]:
    """Split folder name -> the log ids that lie in it."""
    splits: dict[str, list[str]] = {}
    for log_id in sorted(logs):
        splits.setdefault(logs[log_id].parent.name, []).append(log_id)
    return {split: tuple(ids) for split, ids in sorted(splits.items())}


def split_source(
    root: Path, version: str | None = None
) -> tuple[list[Track], dict[str, tuple[str, ...]]]:
    """Every log's track under ROOT and the official splits (the folders they lie in);
    `version` is not used by AV2."""
    logs = find_logs(root)
    return log_tracks(logs), official_splits(logs)
