"""The `sweeps` of the nuScenes info pickle, from the dataset's tables under the export's root.

The cache holds key frames only; the baseline's converter lists, per sample, up to
`MAX_SWEEPS` previous LIDAR_TOP sample_data (following `prev` from the key frame's, key frames
of earlier samples included), each with its calibration, ego pose and `sensor2lidar_*`: the
sweep's lidar frame in the key frame's lidar frame (`obtain_sensor2top`). The tables also name
each scene (for the CAN bus files) and prove the root is the dataset the cache came from: every
cached sample must be a sample of `ROOT/VERSION/sample.json` with a key-frame LIDAR_TOP.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from mapdata.compat.maptr_export_poses import rigid_inverse
from mapdata.compat.maptr_export_table import ExportTable
from mapdata.errors import InputError

MAX_SWEEPS = 10  # the baseline's max_sweeps
LIDAR = "LIDAR_TOP"
SWEEP_TABLES = ("sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor", "scene")


@dataclass(frozen=True)
class NuScenesTables:
    """The records of the tables the sweeps need, by token."""

    folder: Path
    records: dict[str, dict[str, dict[str, Any]]]

    def get(self, table: str, token: str, sample_id: str) -> dict[str, Any]:
        """A record; InputError naming the table and the sample when it is not there."""
        record = self.records[table].get(token)
        if record is None:
            raise InputError(self.folder / f"{table}.json", sample_id, f"no record {token!r}")
        return record


def _read_table(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        raise InputError(path, None, "missing nuScenes table (is --root the cache's dataroot?)")
    try:
        with open(path, "rb") as f:
            records = json.load(f)
    except (OSError, ValueError) as error:
        raise InputError(path, None, f"unreadable nuScenes table: {error}") from error
    if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
        raise InputError(path, None, "not a JSON list of records")
    return records


def read_tables(root: str, version: str) -> NuScenesTables:
    """The tables of `version` under `root`; InputError for a root without them."""
    folder = Path(root) / version
    if not folder.is_dir():
        raise InputError(
            folder, None, f"no nuScenes version folder {version!r} under --root (the cache's)"
        )
    records = {}
    for name in SWEEP_TABLES:
        path = folder / f"{name}.json"
        try:
            records[name] = {r["token"]: r for r in _read_table(path)}
        except KeyError as error:
            raise InputError(path, None, "a record without a 'token'") from error
    return NuScenesTables(folder, records)


def key_lidar_tokens(tables: NuScenesTables, table: ExportTable) -> list[str]:
    """Per cache row, its sample's key-frame LIDAR_TOP sample_data token (the devkit's
    `sample["data"]["LIDAR_TOP"]`); InputError for a sample the tables lack."""
    channel_of = {
        token: tables.records["sensor"].get(c.get("sensor_token"), {}).get("channel")
        for token, c in tables.records["calibrated_sensor"].items()
    }
    key_lidar = {
        r.get("sample_token"): token
        for token, r in tables.records["sample_data"].items()
        if r.get("is_key_frame") and channel_of.get(r.get("calibrated_sensor_token")) == LIDAR
    }
    tokens = []
    for sample_id in table.sample_ids:
        if sample_id not in tables.records["sample"]:
            raise InputError(
                tables.folder / "sample.json",
                sample_id,
                "the cache's sample is not in this dataset: --root is not the dataset the "
                "cache was converted from",
            )
        if sample_id not in key_lidar:
            raise InputError(tables.folder / "sample_data.json", sample_id, f"no key-frame {LIDAR}")
        tokens.append(key_lidar[sample_id])
    return tokens


def scene_names(tables: NuScenesTables, table: ExportTable) -> list[str]:
    """Per cache row, its scene's name (`scene-0123`)."""
    return [
        str(tables.get("scene", scene, sample).get("name", ""))
        for scene, sample in zip(table.scene_ids, table.sample_ids, strict=True)
    ]


def _transforms(quaternions: list[list[float]], translations: list[list[float]]) -> np.ndarray:
    """[N, 4, 4] rigid transforms from (w, x, y, z) quaternions (normalised) and translations."""
    matrices = np.zeros((len(quaternions), 4, 4))
    if quaternions:
        matrices[:, :3, :3] = Rotation.from_quat(quaternions, scalar_first=True).as_matrix()
    matrices[:, :3, 3] = translations
    matrices[:, 3, 3] = 1.0
    return matrices


def lidar_sweeps(
    tables: NuScenesTables, table: ExportTable, key_lidar: list[str], root: str
) -> list[list[dict]]:
    """Per cache row, the baseline's `sweeps` list (newest first, at most MAX_SWEEPS), from
    its key-frame LIDAR_TOP sample_data `key_lidar[row]` (`key_lidar_tokens`)."""
    if table.lidar2ego is None:
        raise ValueError("a nuScenes export needs a table read with nuscenes=True")
    data = tables.records["sample_data"]
    owners, chains = [], []
    for b, token in enumerate(key_lidar):
        record = data[token]
        for _ in range(MAX_SWEEPS):
            if not record.get("prev"):
                break
            record = tables.get("sample_data", record["prev"], table.sample_ids[b])
            owners.append(b)
            chains.append(record)
    sample_of = table.sample_ids
    calibrations = [
        tables.get("calibrated_sensor", r["calibrated_sensor_token"], sample_of[o])
        for r, o in zip(chains, owners, strict=True)
    ]
    poses = [
        tables.get("ego_pose", r["ego_pose_token"], sample_of[o])
        for r, o in zip(chains, owners, strict=True)
    ]
    global_from_sweep = _transforms(
        [p["rotation"] for p in poses], [p["translation"] for p in poses]
    ) @ _transforms([c["rotation"] for c in calibrations], [c["translation"] for c in calibrations])
    lidar_from_global = rigid_inverse(table.ego2global @ table.lidar2ego)
    key_from_sweep = lidar_from_global[np.asarray(owners, dtype=np.int64)] @ global_from_sweep
    rotations = key_from_sweep[:, :3, :3].copy()
    translations = key_from_sweep[:, :3, 3].copy()
    prefix = os.path.join(root, "")
    sweeps: list[list[dict]] = [[] for _ in range(len(table))]
    for i, (record, owner) in enumerate(zip(chains, owners, strict=True)):
        sweeps[owner].append(
            {
                "data_path": prefix + record["filename"],
                "type": "lidar",
                "sample_data_token": record["token"],
                "sensor2ego_translation": calibrations[i]["translation"],
                "sensor2ego_rotation": calibrations[i]["rotation"],
                "ego2global_translation": poses[i]["translation"],
                "ego2global_rotation": poses[i]["rotation"],
                "timestamp": record["timestamp"],
                "sensor2lidar_rotation": rotations[i],
                "sensor2lidar_translation": translations[i],
            }
        )
    return sweeps
