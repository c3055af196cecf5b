"""The nuScenes tables: the dataroot check, table reading, the devkit loaded once per process.

Every failure names the table file and, where there is one, the record: a table that is not
a JSON list, broken JSON, a pose with a NaN or inf, a record pointing at a missing token.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mapdata.converters.nuscenes.profile import PROFILE
from mapdata.errors import InputError

if TYPE_CHECKING:  # the devkit (with scikit-learn and matplotlib) loads where it is used
    from nuscenes.nuscenes import NuScenes

SPLITS = ("train", "val", "test", "mini_train", "mini_val")
TABLES = (
    "attribute",
    "calibrated_sensor",
    "category",
    "ego_pose",
    "instance",
    "log",
    "map",
    "sample",
    "sample_annotation",
    "sample_data",
    "scene",
    "sensor",
    "visibility",
)

# The six cameras of a nuScenes sample, in the baseline's (and the info pickle's) order.
CAMERAS = PROFILE.cameras


def check_dataroot(root: str | Path, version: str) -> Path:
    """The table folder of `version` under `root`, with all 13 tables; else InputError."""
    table_root = Path(root) / version
    if not table_root.is_dir():
        found = (
            sorted(p.name for p in Path(root).glob("v*") if p.is_dir())
            if Path(root).is_dir()
            else []
        )
        raise InputError(
            table_root, None, f"no nuScenes version folder {version!r} (found {found})"
        )
    for table in TABLES:
        if not (table_root / f"{table}.json").is_file():
            raise InputError(table_root / f"{table}.json", None, "missing nuScenes table")
    return table_root


def split_scene_names(split: str, version: str) -> list[str]:
    """Official scene names of a split (nuscenes.utils.splits), checked against the version."""
    if split not in SPLITS:
        raise ValueError(f"unknown nuScenes split {split!r}; expected one of {SPLITS}")
    expected = {"train": "trainval", "val": "trainval", "test": "test"}.get(split, "mini")
    if not version.endswith(expected):
        raise ValueError(f"split {split!r} needs a *-{expected} version, got {version!r}")
    from nuscenes.utils.splits import create_splits_scenes

    return list(create_splits_scenes()[split])


def read_table(path: Path) -> list[dict[str, Any]]:
    """One table: a JSON list of records (objects); InputError naming the file otherwise."""
    try:
        with open(path) as f:
            table = json.load(f)
    except json.JSONDecodeError as error:
        raise InputError(path, None, f"not valid JSON: {error}") from error
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(path, None, f"unreadable table: {error}") from error
    if not isinstance(table, list):
        raise InputError(path, None, "a nuScenes table must be a JSON list of records")
    for index, record in enumerate(table):
        if not isinstance(record, dict):
            raise InputError(path, f"record {index}", "a table record must be a JSON object")
    return table


def _find_bad_table(table_root: Path) -> None:
    """Raise the InputError of the first table that is not a JSON list of records."""
    for table in TABLES:
        read_table(table_root / f"{table}.json")


_DEVKITS: dict[tuple[str, str], NuScenes | InputError] = {}


def load_devkit(root: str, version: str) -> NuScenes:
    """The process's NuScenes instance for (root, version), loaded on first use only.

    Tables the devkit cannot load (bad JSON, a table that is not a list of records, a record
    pointing at a missing token, a log without a map record) raise InputError naming the table;
    the failure is remembered, not retried per task.
    """
    from nuscenes.nuscenes import NuScenes

    key = (str(root), version)
    if key not in _DEVKITS:
        table_root = check_dataroot(root, version)
        try:
            _DEVKITS[key] = NuScenes(version=version, dataroot=str(root), verbose=False)
        except (json.JSONDecodeError, KeyError, AssertionError, TypeError, AttributeError) as error:
            try:  # name the table at fault when one is malformed (only on failure: tables are big)
                _find_bad_table(table_root)
            except InputError as bad_table:
                _DEVKITS[key] = bad_table
            else:
                _DEVKITS[key] = InputError(
                    table_root, None, f"nuscenes-devkit cannot load these tables: {error!r}"
                )
    loaded = _DEVKITS[key]
    if isinstance(loaded, InputError):
        raise loaded
    return loaded


def preload_devkit(root: str, version: str) -> None:
    """Load the tables once per worker process.

    Never raises (a failing pool initializer would kill and respawn workers forever); a bad
    dataset is reported by each task instead, from the remembered failure.
    """
    with contextlib.suppress(InputError):
        load_devkit(root, version)


def pose_matrix(record: dict[str, Any], table: Path) -> np.ndarray:
    """4x4 transform of an ego_pose / calibrated_sensor record ([w, x, y, z] quaternion).

    InputError naming the table and the record's token for a zero or non-finite rotation or a
    translation that is not 3 finite numbers.
    """
    rotation, translation = record["rotation"], record["translation"]
    norm = math.sqrt(sum(v * v for v in rotation)) if len(rotation) == 4 else 0.0
    finite = len(translation) == 3 and all(math.isfinite(v) for v in translation)
    if not math.isfinite(norm) or norm < 1e-9 or not finite:
        raise InputError(table, record["token"], f"invalid pose {rotation!r}, {translation!r}")
    w, x, y, z = (v / norm for v in rotation)
    matrix = np.eye(4)
    matrix[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    matrix[:3, 3] = translation
    return matrix
