"""The columns of a GT cache an info-pickle export reads, as flat numpy arrays, checked complete.

One bulk Arrow read (no per-sample MapSample), with the export order by (scene, timestamp,
sample id) so the output depends only on the cache's content; what the pickle needs and the cache
lacks (a cache of format 1, one without cameras, a camera the baseline reads missing) is an
`InputError` naming the cache, the first sample concerned and what is missing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from mapdata.cache import MapCache
from mapdata.cache.arrow import column_array, fixed_values, list_offsets
from mapdata.errors import InputError

# What both pickles need besides the index (sample_id, scene_id, timestamp_ns).
COLUMNS = (
    "ego2global",
    "cameras",
    "camera_ego2global",
    "lidar_path",
    "instance_class",
    "instance_polyline",
)
# What only the nuScenes pickle needs; prev/next last.
NUSCENES_COLUMNS = ("location", "lidar2ego", "camera_token", "prev_sample_id", "next_sample_id")
STRING_NEEDS = {
    "lidar_path": "the lidar file of each sample (cache format 2)",
    "prev_sample_id": "each sample's previous sample (cache format 2)",
    "next_sample_id": "each sample's next sample (cache format 2)",
}


@dataclass(frozen=True)
class ExportTable:
    """B samples (the cache's rows), each with the same C cameras in `camera_names` order (C
    the baseline's); `order` lists the rows in export order, by (scene, timestamp, sample id),
    so the output depends only on the cache's content (sorting indices, not the Arrow table,
    which is slow for nested columns).

    Camera arrays are [B, C, ...]; sample b holds instances `instance_start[b] :
    instance_start[b + 1]`, instance i vertices `vertex_start[i] : vertex_start[i + 1]`.
    """

    order: list[int]
    sample_ids: list[str]
    scene_ids: list[str]
    timestamps_ns: np.ndarray  # int64 [B]
    ego2global: np.ndarray  # float64 [B, 4, 4], global_from_ego at the sample's time
    camera_names: tuple[str, ...]
    camera_paths: list[list[str]]  # [B][C], relative to the dataset root
    camera_stamps_ns: np.ndarray  # int64 [B, C]
    camera_intrinsics: np.ndarray  # float64 [B, C, 3, 3]
    camera_cam2ego: np.ndarray  # float64 [B, C, 4, 4], ego_from_camera
    camera_ego2global: np.ndarray  # float64 [B, C, 4, 4], global_from_ego at the image's time
    lidar_paths: list[str]
    instance_start: np.ndarray  # int64 [B + 1]
    instance_class: np.ndarray  # int8 [N]
    vertex_start: np.ndarray  # int64 [N + 1]
    vertices: np.ndarray  # float32 [V, 3], GT frame
    # Read for nuScenes only (None otherwise).
    locations: list[str] | None = None
    lidar2ego: np.ndarray | None = None  # float64 [B, 4, 4], ego_from_lidar
    camera_tokens: list[list[str]] | None = None  # [B][C] sample_data tokens
    prev_ids: list[str] | None = None
    next_ids: list[str] | None = None

    def __len__(self) -> int:
        return len(self.sample_ids)


def _first_null(array: pa.Array, ids: Sequence[str]) -> str | None:
    if array.null_count == 0:
        return None
    return ids[int(np.flatnonzero(~np.asarray(array.is_valid()))[0])]


def _missing(cache: Path, sample_id: str, what: str) -> InputError:
    return InputError(
        cache,
        sample_id,
        f"the info pickle needs {what}, which this cache does not hold; rebuild it with this "
        "mapdata (prepare_* --overwrite)",
    )


def _per_camera(
    array: pa.ListArray, ids: Sequence[str], name: str, cache: Path, counts: np.ndarray
) -> pa.Array:
    """The values of a per-camera list column, checked present and aligned with `cameras`."""
    bad = _first_null(array, ids)
    if bad is not None:
        what = {
            "camera_ego2global": "the ego pose at each camera's timestamp (cache format 2)",
            "camera_token": "each camera's sample_data token (cache format 2)",
        }[name]
        raise _missing(cache, bad, what)
    if not np.array_equal(np.diff(list_offsets(array)), counts):
        raise InputError(cache, None, f"column {name!r} is not aligned with 'cameras'")
    return array.flatten()


def _camera_order(
    names: list[str], counts: np.ndarray, ids: Sequence[str], wanted: Sequence[str], cache: Path
) -> np.ndarray:
    """[B, C] flat camera row of each wanted camera of each sample; InputError if one lacks any."""
    starts = np.r_[0, np.cumsum(counts)]
    rows = np.zeros((len(ids), len(wanted)), dtype=np.int64)
    for b in range(len(ids)):
        own = names[starts[b] : starts[b + 1]]
        if not own:
            raise InputError(
                cache,
                ids[b],
                "sample has no cameras (a cache of AV2 --frames poses logs?): the info pickle "
                f"needs the images of {list(wanted)}; convert the sensor logs (--frames sensor)",
            )
        lookup = {name: i for i, name in enumerate(own)}
        absent = [name for name in wanted if name not in lookup]
        if absent:
            raise InputError(cache, ids[b], f"sample lacks the camera(s) {absent}")
        rows[b] = [starts[b] + lookup[name] for name in wanted]
    return rows


def read_export_table(
    cache: MapCache, camera_names: Sequence[str], *, nuscenes: bool
) -> ExportTable:
    """Every row of `cache` (opened with interval 1), the wanted cameras in `camera_names`
    order; `nuscenes` also reads (and requires) what only the nuScenes pickle holds."""
    path = cache.path
    ids, scenes, stamps = cache.sample_ids, cache.scene_ids, cache.timestamps_ns
    table = cache.read_columns(COLUMNS + NUSCENES_COLUMNS if nuscenes else COLUMNS)
    order = sorted(range(len(ids)), key=lambda i: (scenes[i], int(stamps[i]), ids[i]))
    n = len(ids)
    cameras = column_array(table, "cameras")
    counts = np.diff(list_offsets(cameras))
    struct = cameras.flatten()
    rows = _camera_order(struct.field("name").to_pylist(), counts, ids, camera_names, path)
    strings = {}
    for name in ("lidar_path", *(NUSCENES_COLUMNS[-2:] if nuscenes else ())):
        array = column_array(table, name)
        bad = _first_null(array, ids)
        if bad is not None:
            raise _missing(path, bad, STRING_NEEDS[name])
        strings[name] = array.to_pylist()
    flat = rows.reshape(-1)
    paths = np.array(struct.field("path").to_pylist(), dtype=object)[flat]
    poses = _per_camera(
        column_array(table, "camera_ego2global"), ids, "camera_ego2global", path, counts
    )
    tokens = None
    if nuscenes:
        values = _per_camera(column_array(table, "camera_token"), ids, "camera_token", path, counts)
        tokens = np.array(values.to_pylist(), dtype=object)[flat].reshape(n, -1).tolist()
    classes = column_array(table, "instance_class")
    line_values = column_array(table, "instance_polyline").flatten()
    return ExportTable(
        order=order,
        sample_ids=ids,
        scene_ids=scenes,
        timestamps_ns=stamps,
        ego2global=fixed_values(column_array(table, "ego2global"), (n, 4, 4)),
        camera_names=tuple(camera_names),
        camera_paths=paths.reshape(n, -1).tolist(),
        camera_stamps_ns=struct.field("timestamp_ns").to_numpy()[rows],
        camera_intrinsics=fixed_values(struct.field("intrinsics"), (-1, 3, 3))[rows],
        camera_cam2ego=fixed_values(struct.field("cam2ego"), (-1, 4, 4))[rows],
        camera_ego2global=fixed_values(poses, (-1, 4, 4))[rows],
        lidar_paths=strings["lidar_path"],
        instance_start=list_offsets(classes),
        instance_class=classes.flatten().to_numpy(zero_copy_only=False),
        vertex_start=list_offsets(line_values),
        vertices=fixed_values(line_values.flatten(), (-1, 3)),
        locations=column_array(table, "location").to_pylist() if nuscenes else None,
        lidar2ego=fixed_values(column_array(table, "lidar2ego"), (n, 4, 4)) if nuscenes else None,
        camera_tokens=tokens,
        prev_ids=strings.get("prev_sample_id"),
        next_ids=strings.get("next_sample_id"),
    )
