"""The key-frame records of a nuScenes version, read once in the driver and shipped per scene.

The devkit's `NuScenes` loads all 13 tables, every sweep and annotation included, into each
process that asks: for v1.0-trainval (sample_data and ego_pose ≈ 2.6 M records each) that is
gigabytes and tens of seconds per worker. The GT needs only the key frames: per scene its
samples, their LIDAR_TOP and camera sample_data, those records' ego poses and calibrations.
`read_scenes` reads exactly those from the JSON tables, once, in the process that lists the
tasks (sample_data and ego_pose record by record, sweeps and unused poses dropped as they are
read); each task then carries its scene's `SceneRecords` (a few hundred kB), which the scene
reader queries with the devkit's own `get(table, token)`. What the devkit's reverse index adds
to the records (`sample["data"]`: channel -> key-frame sample_data token, the last one in file
order; `sample_data["channel"]` from its calibrated_sensor's sensor) is rebuilt the same way.
The annotation tables (sample_annotation, instance, category, attribute, visibility) are not
read: the map GT does not use them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapdata.converters.nuscenes.tables import (
    CAMERAS,
    RawSkip,
    check_dataroot,
    iter_table,
    read_table,
)
from mapdata.errors import InputError

LIDAR = "LIDAR_TOP"
CHANNELS = frozenset((LIDAR, *CAMERAS))
# The fields of a key-frame sample_data record the GT and the info-pickle export use.
_DATA_FIELDS = (
    "token",
    "sample_token",
    "ego_pose_token",
    "calibrated_sensor_token",
    "timestamp",
    "filename",
    "width",
    "height",
)
# Sweeps (is_key_frame false, null or absent: dropped below) are skipped before decoding.
_SWEEPS = RawSkip("is_key_frame", frozenset((None, "false", "null")), listed=True)


@dataclass(frozen=True)
class SceneRecords:
    """One scene's records: the scene, its location and, per table, token -> record of its
    samples, their key-frame sample_data, ego poses and calibrations (picklable)."""

    scene: dict[str, Any]
    location: str
    tables: dict[str, dict[str, dict[str, Any]]]

    def get(self, table: str, token: str) -> dict[str, Any]:
        """The record `token` of `table`, as `NuScenes.get`; KeyError when it is not here."""
        if table == "scene" and token == self.scene["token"]:
            return self.scene
        return self.tables[table][token]

    @property
    def num_samples(self) -> int:
        return len(self.tables["sample"])


def _field(path: Path, record: dict[str, Any], name: str) -> Any:
    try:
        return record[name]
    except KeyError:
        raise InputError(path, record.get("token"), f"record lacks {name!r}") from None


def _locations(table_root: Path) -> dict[str, str]:
    """log token -> location; every log must be listed by a map record (the devkit's rule)."""
    mapped: set[str] = set()
    map_path = table_root / "map.json"
    for record in read_table(map_path):
        mapped.update(record.get("log_tokens", ()))
    path = table_root / "log.json"
    locations = {}
    for log in read_table(path):
        token = _field(path, log, "token")
        if token not in mapped:
            raise InputError(map_path, f"log {token}", "no map record lists this log")
        locations[token] = _field(path, log, "location")
    return locations


def _channels(table_root: Path) -> dict[str, str]:
    """calibrated_sensor token -> its sensor's channel."""
    path = table_root / "sensor.json"
    channel = {_field(path, s, "token"): _field(path, s, "channel") for s in read_table(path)}
    path = table_root / "calibrated_sensor.json"
    channels = {}
    for record in read_table(path):
        sensor = _field(path, record, "sensor_token")
        if sensor not in channel:
            raise InputError(path, record.get("token"), f"sensor {sensor!r} is not in sensor.json")
        channels[_field(path, record, "token")] = channel[sensor]
    return channels


def _key_frame_data(
    table_root: Path, samples: dict[str, dict[str, Any]], channels: dict[str, str]
) -> dict[str, dict[str, Any]]:
    """The key-frame LIDAR_TOP and camera sample_data (the fields the GT uses, `channel`
    added), each sample's `data` filled in as the devkit does; sweeps are not kept."""
    path = table_root / "sample_data.json"
    kept: dict[str, dict[str, Any]] = {}
    for record in iter_table(path, _SWEEPS):
        if not record.get("is_key_frame"):
            continue
        calibration = _field(path, record, "calibrated_sensor_token")
        if calibration not in channels:
            raise InputError(
                path, record.get("token"), f"calibrated_sensor {calibration!r} is not in the table"
            )
        channel = channels[calibration]
        sample_token = _field(path, record, "sample_token")
        if sample_token not in samples:
            raise InputError(
                path, record.get("token"), f"sample {sample_token!r} is not in the table"
            )
        if channel not in CHANNELS:
            continue
        data = {name: _field(path, record, name) for name in _DATA_FIELDS}
        data["channel"] = channel
        samples[sample_token]["data"][channel] = data["token"]
        kept[data["token"]] = data
    return kept


def _poses(table_root: Path, wanted: set[str]) -> dict[str, dict[str, Any]]:
    """The ego_pose records whose tokens are `wanted` (token, rotation, translation)."""
    path = table_root / "ego_pose.json"
    poses = {}
    for record in iter_table(path, _unwanted_poses(wanted)):
        token = _field(path, record, "token")
        if token in wanted:
            poses[token] = {
                "token": token,
                "rotation": _field(path, record, "rotation"),
                "translation": _field(path, record, "translation"),
            }
    return poses


def _unwanted_poses(wanted: set[str]) -> RawSkip | None:
    """ego_pose records to skip undecoded: a token that is a plain string not `wanted` (a
    record without a token is decoded, so that it is reported). None (decode every record)
    when a wanted token is not a string: its raw text is not one form."""
    if not all(isinstance(token, str) for token in wanted):
        return None
    return RawSkip("token", frozenset((None, *(f'"{token}"' for token in wanted))), listed=False)


def _scene_samples(scene: dict[str, Any], samples: dict[str, dict[str, Any]]) -> list[str]:
    """The scene's sample chain from its first sample, up to a missing token (the scene's
    conversion then reports it, as the devkit's lookup would)."""
    tokens = []
    token = scene.get("first_sample_token")
    while token and token in samples and len(tokens) <= len(samples):
        tokens.append(token)
        token = samples[token].get("next")
    return tokens


def read_scenes(root: str | Path, version: str) -> dict[str, SceneRecords]:
    """scene token -> SceneRecords of every scene of the version's tables.

    InputError naming the table (and the record) for a table that is not a JSON list of
    objects, broken JSON, a record without a field the GT reads, a key-frame sample_data whose
    calibrated_sensor, sensor or sample is not in its table, or a log no map record lists.
    A scene whose records point at a missing sample, pose or calibration is returned with
    what exists; converting it reports the missing token.
    """
    table_root = check_dataroot(root, version)
    locations = _locations(table_root)
    channels = _channels(table_root)
    path = table_root / "sample.json"
    samples: dict[str, dict[str, Any]] = {}
    for record in read_table(path):
        token = _field(path, record, "token")
        samples[token] = {
            "token": token,
            "timestamp": _field(path, record, "timestamp"),
            "prev": _field(path, record, "prev"),
            "next": _field(path, record, "next"),
            "data": {},
        }
    data = _key_frame_data(table_root, samples, channels)
    poses = _poses(table_root, {d["ego_pose_token"] for d in data.values()})
    calibration_path = table_root / "calibrated_sensor.json"
    calibrations = {
        record["token"]: {
            "token": record["token"],
            "rotation": _field(calibration_path, record, "rotation"),
            "translation": _field(calibration_path, record, "translation"),
            "camera_intrinsic": _field(calibration_path, record, "camera_intrinsic"),
        }
        for record in read_table(calibration_path)
    }
    path = table_root / "scene.json"
    scenes = {}
    for scene in read_table(path):
        token = _field(path, scene, "token")
        log = _field(path, scene, "log_token")
        location = locations.get(log)
        if location is None:
            raise InputError(path, token, f"log {log!r} is not in log.json")
        scenes[token] = _scene_records(
            scene, location, _scene_samples(scene, samples), samples, data, poses, calibrations
        )
    return scenes


def _scene_records(
    scene: dict[str, Any],
    location: str,
    sample_tokens: Iterable[str],
    samples: dict[str, dict[str, Any]],
    data: dict[str, dict[str, Any]],
    poses: dict[str, dict[str, Any]],
    calibrations: dict[str, dict[str, Any]],
) -> SceneRecords:
    tables: dict[str, dict[str, dict[str, Any]]] = {
        "sample": {},
        "sample_data": {},
        "ego_pose": {},
        "calibrated_sensor": {},
    }
    for token in sample_tokens:
        sample = samples[token]
        tables["sample"][token] = sample
        for data_token in sample["data"].values():
            record = data[data_token]
            tables["sample_data"][data_token] = record
            if record["ego_pose_token"] in poses:
                tables["ego_pose"][record["ego_pose_token"]] = poses[record["ego_pose_token"]]
            calibration = calibrations[record["calibrated_sensor_token"]]
            tables["calibrated_sensor"][calibration["token"]] = calibration
    return SceneRecords(scene, location, tables)
