"""The Arrow schema of a cache shard and the MapSample <-> Arrow table conversion.

The column names and types are the contract of docs/design.md ("Cache format"). Conversion works on
whole batches with flat numpy buffers and offsets (no per-value Python objects), so that writing
and reading stay fast.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from mapdata.cache.arrow import (
    column_array,
    fixed_list,
    fixed_values,
    list_offsets,
    offsets_array,
)
from mapdata.cache.format2 import (
    FORMAT_2_FIELDS,
    SAMPLE_STRING_COLUMNS,
    camera_values,
    format2_arrays,
)
from mapdata.cache.format3 import FORMAT_3_FIELDS, check_format3, format3_arrays, format3_values
from mapdata.errors import InputError
from mapdata.types import CameraRecord, GTConfig, MapSample

# Bump when the shard schema or the manifest layout changes. 2 added FORMAT_2_COLUMNS, 3 added
# FORMAT_3_COLUMNS; shards of an older format lack them and read them as null (None).
FORMAT_VERSION = 3

# Columns always read by the reader (its index); the rest are optional projections.
INDEX_COLUMNS = ("sample_id", "scene_id", "timestamp_ns")
STRING_COLUMNS = ("sample_id", "dataset", "split", "scene_id", "location")
CAMERA_TYPE = pa.struct(
    [
        ("name", pa.string()),
        ("path", pa.string()),
        ("timestamp_ns", pa.int64()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("intrinsics", pa.list_(pa.float64(), 9)),
        ("cam2ego", pa.list_(pa.float64(), 16)),
    ]
)


def cache_schema(config: GTConfig) -> pa.Schema:
    """The shard schema for a config (instance_points has num_points * 3 values per instance)."""
    return pa.schema(
        [
            ("sample_id", pa.string()),
            ("dataset", pa.string()),
            ("split", pa.string()),
            ("scene_id", pa.string()),
            ("location", pa.string()),
            ("timestamp_ns", pa.int64()),
            ("ego2global", pa.list_(pa.float64(), 16)),
            ("lidar2ego", pa.list_(pa.float64(), 16)),
            ("cameras", pa.list_(CAMERA_TYPE)),
            ("instance_class", pa.list_(pa.int8())),
            ("instance_closed", pa.list_(pa.bool_())),
            ("instance_polyline", pa.list_(pa.list_(pa.list_(pa.float32(), 3)))),
            ("instance_points", pa.list_(pa.list_(pa.float32(), config.num_points * 3))),
            ("mask", pa.binary()),
            *FORMAT_2_FIELDS,
            *FORMAT_3_FIELDS,
        ]
    )


COLUMN_NAMES: tuple[str, ...] = tuple(cache_schema(GTConfig()).names)


def check_sample(sample: MapSample, config: GTConfig, where: str | Path) -> None:
    """Raise InputError (naming `where` and the sample) unless the sample fits the schema exactly.

    Dtypes are checked, not cast: a silent float64 -> float32 cast would break bit-exact
    round trips and hide a converter bug.
    """

    def fail(problem: str) -> None:
        raise InputError(where, sample.sample_id, problem)

    for name in STRING_COLUMNS:
        if not isinstance(getattr(sample, name), str):
            fail(f"{name} must be a str, got {type(getattr(sample, name)).__name__}")
    if not isinstance(sample.timestamp_ns, int | np.integer):
        fail(f"timestamp_ns must be an int, got {sample.timestamp_ns!r}")
    for name in ("ego2global", "lidar2ego"):
        matrix = np.asarray(getattr(sample, name))
        if matrix.shape != (4, 4) or matrix.dtype != np.float64:
            fail(f"{name} must be float64 [4, 4], got {matrix.dtype} {list(matrix.shape)}")
    classes, closed = sample.instance_class, sample.instance_closed
    if not (isinstance(classes, np.ndarray) and classes.dtype == np.int8 and classes.ndim == 1):
        fail("instance_class must be an int8 [N] array")
    n = len(classes)
    if not (isinstance(closed, np.ndarray) and closed.dtype == np.bool_ and closed.shape == (n,)):
        fail(f"instance_closed must be a bool [{n}] array")
    if len(sample.instance_polyline) != n:
        fail(f"instance_polyline has {len(sample.instance_polyline)} lines for {n} instances")
    for i, line in enumerate(sample.instance_polyline):
        if not (isinstance(line, np.ndarray) and line.dtype == np.float32):
            fail(f"instance_polyline[{i}] must be a float32 array")
        if line.ndim != 2 or line.shape[1] != 3:
            fail(f"instance_polyline[{i}] must be [K, 3], got {list(line.shape)}")
        if not np.isfinite(line).all():
            fail(f"instance_polyline[{i}] has a non-finite coordinate (NaN or inf)")
    points = sample.instance_points
    want = (n, config.num_points, 3)
    if not (isinstance(points, np.ndarray) and points.dtype == np.float32):
        fail("instance_points must be a float32 array")
    if points.shape != want and not (n == 0 and points.size == 0):
        fail(f"instance_points must be {list(want)}, got {list(points.shape)}")
    if not np.isfinite(points).all():
        bad = int(np.flatnonzero(~np.isfinite(points).reshape(n, -1).all(axis=1))[0])
        fail(f"instance_points[{bad}] has a non-finite coordinate (NaN or inf)")
    if sample.mask is not None:
        mask = sample.mask
        if not (isinstance(mask, np.ndarray) and mask.dtype == np.uint8):
            fail("mask must be a uint8 array or None")
        if mask.shape != config.raster_shape:
            fail(f"mask must be {list(config.raster_shape)}, got {list(mask.shape)}")
        if mask.size and mask.max() > 1:
            fail("mask values must be 0 or 1 (it is stored bit-packed)")
    for j, camera in enumerate(sample.cameras):
        if np.asarray(camera.intrinsics).shape != (3, 3):
            fail(f"cameras[{j}].intrinsics must be [3, 3]")
        if np.asarray(camera.cam2ego).shape != (4, 4):
            fail(f"cameras[{j}].cam2ego must be [4, 4]")
        if camera.ego2global is not None and np.asarray(camera.ego2global).shape != (4, 4):
            fail(f"cameras[{j}].ego2global must be [4, 4] or None")
        if camera.token is not None and not isinstance(camera.token, str):
            fail(f"cameras[{j}].token must be a str or None")
    for name in ("ego2global", "token"):
        present = [getattr(camera, name) is not None for camera in sample.cameras]
        if any(present) and not all(present):
            fail(f"cameras[{present.index(False)}].{name} is None while other cameras have one")
    for name in ("lidar_path", "prev_sample_id", "next_sample_id"):
        value = getattr(sample, name)
        if value is not None and not isinstance(value, str):
            fail(f"{name} must be a str or None, got {type(value).__name__}")
    problem = check_format3(sample)
    if problem is not None:
        fail(problem)


def _cameras_array(samples: Sequence[MapSample]) -> pa.ListArray:
    cameras: list[CameraRecord] = [c for s in samples for c in s.cameras]
    intrinsics = np.array([np.asarray(c.intrinsics, np.float64) for c in cameras]).reshape(-1, 9)
    cam2ego = np.array([np.asarray(c.cam2ego, np.float64) for c in cameras]).reshape(-1, 16)
    struct = pa.StructArray.from_arrays(
        [
            pa.array([c.name for c in cameras], pa.string()),
            pa.array([c.path for c in cameras], pa.string()),
            pa.array([int(c.timestamp_ns) for c in cameras], pa.int64()),
            pa.array([int(c.width) for c in cameras], pa.int32()),
            pa.array([int(c.height) for c in cameras], pa.int32()),
            fixed_list(intrinsics, 9, pa.float64()),
            fixed_list(cam2ego, 16, pa.float64()),
        ],
        fields=list(CAMERA_TYPE),
    )
    return pa.ListArray.from_arrays(offsets_array([len(s.cameras) for s in samples]), struct)


def samples_to_table(samples: Sequence[MapSample], config: GTConfig) -> pa.Table:
    """Build one Arrow table (rows in the given order) from checked samples."""
    schema = cache_schema(config)
    counts = np.array([s.num_instances for s in samples], dtype=np.int64)
    polylines = [line for s in samples for line in s.instance_polyline]
    vertex_counts = np.array([len(line) for line in polylines], dtype=np.int64)
    flat_vertices = (
        np.concatenate(polylines).astype(np.float32, copy=False)
        if polylines
        else np.zeros((0, 3), np.float32)
    )
    values_per_instance = config.num_points * 3
    points = [s.instance_points.reshape(-1, values_per_instance) for s in samples]
    flat_points = np.concatenate(points) if points else np.zeros((0, values_per_instance))
    classes = np.concatenate([s.instance_class for s in samples]) if samples else np.zeros(0)
    closed = np.concatenate([s.instance_closed for s in samples]) if samples else np.zeros(0)
    instance_offsets = offsets_array(counts)
    masks = [None if s.mask is None else np.packbits(s.mask, axis=None).tobytes() for s in samples]
    columns = {
        "sample_id": pa.array([s.sample_id for s in samples], pa.string()),
        "dataset": pa.array([s.dataset for s in samples], pa.string()),
        "split": pa.array([s.split for s in samples], pa.string()),
        "scene_id": pa.array([s.scene_id for s in samples], pa.string()),
        "location": pa.array([s.location for s in samples], pa.string()),
        "timestamp_ns": pa.array([int(s.timestamp_ns) for s in samples], pa.int64()),
        "ego2global": fixed_list(np.array([s.ego2global for s in samples]), 16, pa.float64()),
        "lidar2ego": fixed_list(np.array([s.lidar2ego for s in samples]), 16, pa.float64()),
        "cameras": _cameras_array(samples),
        "instance_class": pa.ListArray.from_arrays(
            instance_offsets, pa.array(classes.astype(np.int8), pa.int8())
        ),
        "instance_closed": pa.ListArray.from_arrays(
            instance_offsets, pa.array(closed.astype(np.bool_), pa.bool_())
        ),
        "instance_polyline": pa.ListArray.from_arrays(
            instance_offsets,
            pa.ListArray.from_arrays(
                offsets_array(vertex_counts), fixed_list(flat_vertices, 3, pa.float32())
            ),
        ),
        "instance_points": pa.ListArray.from_arrays(
            instance_offsets,
            fixed_list(flat_points.astype(np.float32), values_per_instance, pa.float32()),
        ),
        "mask": pa.array(masks, pa.binary()),
        **format2_arrays(samples),
        **format3_arrays(samples),
    }
    return pa.Table.from_arrays([columns[name] for name in schema.names], schema=schema)


def with_columns(table: pa.Table, config: GTConfig, names: Sequence[str]) -> pa.Table:
    """`table` with exactly these columns of the shard schema, in this order: a column the
    table lacks (a shard of an older format) comes back all null."""
    schema = cache_schema(config)
    present = set(table.column_names)
    columns = [
        table.column(name) if name in present else pa.nulls(table.num_rows, schema.field(name).type)
        for name in names
    ]
    return pa.Table.from_arrays(columns, schema=pa.schema([schema.field(n) for n in names]))


def empty_table(config: GTConfig, names: Sequence[str]) -> pa.Table:
    """A table of no rows with these columns of the shard schema."""
    schema = cache_schema(config)
    return pa.schema([schema.field(name) for name in names]).empty_table()


def _unpack_mask(blob: bytes | None, config: GTConfig) -> np.ndarray | None:
    if blob is None:
        return None
    shape = config.raster_shape
    size = shape[0] * shape[1] * shape[2]
    bits = np.frombuffer(blob, dtype=np.uint8)
    return np.unpackbits(bits, count=size).reshape(shape)


def _cameras_from_array(
    array: pa.ListArray, table: pa.Table | None = None
) -> list[list[CameraRecord]]:
    offsets = list_offsets(array)
    struct = array.flatten()
    names = struct.field("name").to_pylist()
    paths = struct.field("path").to_pylist()
    stamps = struct.field("timestamp_ns").to_pylist()
    widths = struct.field("width").to_pylist()
    heights = struct.field("height").to_pylist()
    intrinsics = fixed_values(struct.field("intrinsics"), (-1, 3, 3))
    cam2ego = fixed_values(struct.field("cam2ego"), (-1, 4, 4))
    no_values: list[object] = [None] * len(names)
    poses = (
        no_values if table is None else camera_values(table, "camera_ego2global", offsets, "pose")
    )
    tokens = no_values if table is None else camera_values(table, "camera_token", offsets, "str")
    poses, tokens = poses or no_values, tokens or no_values
    records = [
        CameraRecord(
            names[j],
            paths[j],
            stamps[j],
            widths[j],
            heights[j],
            intrinsics[j],
            cam2ego[j],
            poses[j],  # type: ignore[arg-type]
            tokens[j],  # type: ignore[arg-type]
        )
        for j in range(len(names))
    ]
    return [records[offsets[i] : offsets[i + 1]] for i in range(len(array))]


def table_to_samples(table: pa.Table, config: GTConfig, *, with_mask: bool) -> list[MapSample]:
    """Decode rows of a shard table into MapSamples (numpy arrays, views where possible).

    Columns missing from `table` (projected away) get empty values: "" for strings, 0 for
    timestamp_ns, NaN matrices for poses, no cameras, no instances, mask None; the format-2
    columns (absent or null in older shards) give None.
    """
    n = table.num_rows
    names = set(table.column_names)

    def strings(name: str) -> list[str]:
        return column_array(table, name).to_pylist() if name in names else [""] * n

    sample_ids = strings("sample_id")
    datasets, splits = strings("dataset"), strings("split")
    scene_ids, locations = strings("scene_id"), strings("location")
    stamps = [0] * n
    if "timestamp_ns" in names:
        stamps = column_array(table, "timestamp_ns").to_numpy().tolist()
    unknown_pose = np.full((n, 4, 4), np.nan)
    ego2global = (
        fixed_values(column_array(table, "ego2global"), (n, 4, 4))
        if "ego2global" in names
        else unknown_pose
    )
    lidar2ego = (
        fixed_values(column_array(table, "lidar2ego"), (n, 4, 4))
        if "lidar2ego" in names
        else unknown_pose
    )
    cameras = (
        _cameras_from_array(column_array(table, "cameras"), table) if "cameras" in names else None
    )
    lidar_paths, prevs, nexts = (
        column_array(table, name).to_pylist() if name in names else [None] * n
        for name in SAMPLE_STRING_COLUMNS
    )
    nearest_train = format3_values(table, n)

    instance_offsets: np.ndarray | None = None
    classes = closed = points = None
    if "instance_class" in names:
        array = column_array(table, "instance_class")
        instance_offsets = list_offsets(array)
        classes = array.flatten().to_numpy()
    if "instance_closed" in names:
        array = column_array(table, "instance_closed")
        instance_offsets = list_offsets(array)
        closed = array.flatten().to_numpy(zero_copy_only=False)
    if "instance_points" in names:
        array = column_array(table, "instance_points")
        instance_offsets = list_offsets(array)
        points = fixed_values(array.flatten(), (-1, config.num_points, 3))
    polylines: list[np.ndarray] | None = None
    if "instance_polyline" in names:
        array = column_array(table, "instance_polyline")
        instance_offsets = list_offsets(array)
        lines = array.flatten()
        vertex_offsets = list_offsets(lines)
        vertices = fixed_values(lines.flatten(), (-1, 3))
        bounds = vertex_offsets.tolist()
        polylines = [vertices[a:b] for a, b in itertools.pairwise(bounds)]
    masks = column_array(table, "mask").to_pylist() if with_mask else [None] * n

    samples = []
    for i in range(n):
        sample = MapSample(
            sample_id=sample_ids[i],
            dataset=datasets[i],
            split=splits[i],
            scene_id=scene_ids[i],
            location=locations[i],
            timestamp_ns=stamps[i],
            ego2global=ego2global[i],
            lidar2ego=lidar2ego[i],
            cameras=cameras[i] if cameras is not None else [],
            mask=_unpack_mask(masks[i], config),
            lidar_path=lidar_paths[i],
            prev_sample_id=prevs[i],
            next_sample_id=nexts[i],
            nearest_train_m=nearest_train[i],
        )
        if instance_offsets is not None:
            lo, hi = instance_offsets[i], instance_offsets[i + 1]
            if classes is not None:
                sample.instance_class = classes[lo:hi]
            if closed is not None:
                sample.instance_closed = closed[lo:hi]
            if points is not None:
                sample.instance_points = points[lo:hi]
            if polylines is not None:
                sample.instance_polyline = polylines[lo:hi]
        samples.append(sample)
    return samples
