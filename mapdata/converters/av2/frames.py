"""Which frames of an AV2 log become samples: poses, calibration, sensor timestamps.

Two modes. `sensor`: one frame per lidar sweep (`sensors/lidar/<ts>.feather`) whose seven ring
cameras all have an image within `CAMERA_TOLERANCE_NS` (else a counted discard). `poses`: one
frame per 1/hz tick of the pose timeline, at the nearest pose, for logs shipped without sensor
files. Either way a frame with no pose within `POSE_TOLERANCE_NS` is a counted `pose_gap` discard.

The ego pose of a sweep and of each image is the pose row at its exact timestamp, as real logs
have one at every lidar and camera timestamp (and the baseline's `get_city_SE3_ego` requires).
Where a log lacks it, the pose is interpolated between the two rows around it (translation
linearly, rotation by slerp; the nearest row at either end of the stream), and a warning per log
counts those sweeps and images: never silently.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mapdata.converters.av2.profile import PROFILE
from mapdata.errors import InputError
from mapdata.types import CameraRecord, Discard, DiscardReason

if TYPE_CHECKING:  # pyarrow loads with the first table read: `prepare_av2 --help` needs none
    import pyarrow as pa

RING_CAMERAS: tuple[str, ...] = PROFILE.cameras
LIDAR = "up_lidar"
POSES_FILE = "city_SE3_egovehicle.feather"
# Half a 10 Hz frame: a frame farther than this from any pose sits in a gap of the pose stream.
POSE_TOLERANCE_NS = 50_000_000
# Half the 20 Hz camera period: the nearest image of an on-time camera is never farther away.
CAMERA_TOLERANCE_NS = 25_000_000
FRAME_MODES = ("sensor", "poses")
# A quaternion shorter than this has no rotation to normalize to.
MIN_QUATERNION_NORM = 1e-9

LOGGER = logging.getLogger(__name__)
_POSE_COLUMNS = ("timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")


@dataclass(frozen=True)
class Poses:
    """city_from_ego per timestamp: int64 [T] sorted, float64 [T, 4, 4]."""

    timestamps_ns: np.ndarray
    matrices: np.ndarray


@dataclass(frozen=True)
class Calibration:
    """ego_from_sensor per sensor name, and (intrinsics [3, 3], width, height) per camera."""

    ego_from_sensor: dict[str, np.ndarray]
    cameras: dict[str, tuple[np.ndarray, int, int]]


@dataclass(frozen=True)
class FrameSpec:
    """One frame to convert: its sample time, the ego pose then (city_from_ego [4, 4]), its
    camera records, and its lidar sweep's file relative to the dataset root (None in `poses`
    mode)."""

    timestamp_ns: int
    city_from_ego: np.ndarray
    cameras: list[CameraRecord]
    lidar_path: str | None = None


def _se3(quat_wxyz: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """[N, 4, 4] rigid transforms from scalar-first quaternions and translations."""
    from av2.geometry.geometry import quat_to_mat  # scipy: loaded by the conversion only

    matrices = np.zeros((len(quat_wxyz), 4, 4))
    if len(quat_wxyz):
        matrices[:, :3, :3] = quat_to_mat(quat_wxyz)
    matrices[:, :3, 3] = translation
    matrices[:, 3, 3] = 1.0
    return matrices


def _read_table(path: Path, record: str, columns: tuple[str, ...]) -> pa.Table:
    import pyarrow as pa
    import pyarrow.feather as feather

    if not path.is_file():
        raise InputError(path, record, "file missing")
    try:
        table = feather.read_table(path)
    except (pa.ArrowInvalid, OSError) as error:
        raise InputError(path, record, f"unreadable feather file: {error}") from error
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise InputError(path, record, f"missing column(s) {missing}")
    return table


def _float_columns(table: pa.Table, names: tuple[str, ...], path: Path, record: str) -> np.ndarray:
    values = np.stack([table[c].to_numpy().astype(np.float64) for c in names], axis=1)
    if not np.isfinite(values).all():
        row = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
        raise InputError(path, f"{record} row {row}", "non-finite (NaN/inf) value")
    return values


def _check_quaternions(quat_wxyz: np.ndarray, path: Path, record: str) -> None:
    """Refuse zero (or near-zero) quaternions: they encode no rotation."""
    short = np.linalg.norm(quat_wxyz, axis=1) < MIN_QUATERNION_NORM
    if short.any():
        row = int(np.flatnonzero(short)[0])
        raise InputError(path, f"{record} row {row}", "zero quaternion (qw, qx, qy, qz)")


def _timestamps(table: pa.Table, path: Path, record: str) -> np.ndarray:
    """The int64 `timestamp_ns` column; another type is refused, never cast."""
    import pyarrow as pa

    kind = table.schema.field("timestamp_ns").type
    if not pa.types.is_integer(kind):
        raise InputError(path, record, f"timestamp_ns must be an integer column, got {kind}")
    return table["timestamp_ns"].to_numpy().astype(np.int64)


def read_poses(log_dir: Path) -> Poses:
    """The log's ego poses, sorted by time; an InputError for a missing, empty or broken file."""
    path = log_dir / POSES_FILE
    table = _read_table(path, log_dir.name, _POSE_COLUMNS)
    if table.num_rows == 0:
        raise InputError(path, log_dir.name, "no poses: the log has not a single frame")
    timestamps = _timestamps(table, path, log_dir.name)
    values = _float_columns(table, _POSE_COLUMNS[1:], path, log_dir.name)
    _check_quaternions(values[:, :4], path, log_dir.name)
    order = np.argsort(timestamps, kind="stable")
    timestamps, values = timestamps[order], values[order]
    if (np.diff(timestamps) == 0).any():
        raise InputError(path, log_dir.name, "duplicate pose timestamps")
    return Poses(timestamps, _se3(values[:, :4], values[:, 4:]))


def read_calibration(log_dir: Path) -> Calibration | None:
    """Sensor extrinsics and camera intrinsics; None when the log has no calibration folder."""
    folder = log_dir / "calibration"
    if not folder.is_dir():
        return None
    extrinsics_path = folder / "egovehicle_SE3_sensor.feather"
    extr = _read_table(extrinsics_path, log_dir.name, ("sensor_name", *_POSE_COLUMNS[1:]))
    values = _float_columns(extr, _POSE_COLUMNS[1:], extrinsics_path, log_dir.name)
    _check_quaternions(values[:, :4], extrinsics_path, log_dir.name)
    matrices = _se3(values[:, :4], values[:, 4:])
    names = [str(n) for n in extr["sensor_name"].to_pylist()]
    ego_from_sensor = {name: matrices[i] for i, name in enumerate(names)}
    intrinsics_path = folder / "intrinsics.feather"
    int_columns = ("fx_px", "fy_px", "cx_px", "cy_px", "height_px", "width_px")
    intr = _read_table(intrinsics_path, log_dir.name, ("sensor_name", *int_columns))
    k = _float_columns(intr, int_columns, intrinsics_path, log_dir.name)
    cameras = {}
    for i, name in enumerate(str(n) for n in intr["sensor_name"].to_pylist()):
        fx, fy, cx, cy, height, width = k[i]
        matrix = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        cameras[name] = (matrix, int(width), int(height))
    return Calibration(ego_from_sensor, cameras)


def ego_from_lidar(calibration: Calibration | None) -> np.ndarray:
    """ego_from_up_lidar, or the identity when the log ships no calibration."""
    if calibration is None or LIDAR not in calibration.ego_from_sensor:
        return np.eye(4)
    return calibration.ego_from_sensor[LIDAR].copy()


def sensor_timestamps(folder: Path, suffix: str) -> np.ndarray:
    """Sorted int64 timestamps from the `<timestamp_ns><suffix>` file names in `folder` (the
    first misnamed one, in name order, is an InputError). Names as strings, not Paths: a log
    has thousands of images, and sorting Path objects cost more than the GT of a frame."""
    if not folder.is_dir():
        return np.zeros(0, np.int64)
    names = sorted(e.name for e in os.scandir(folder) if e.name.endswith(suffix))
    stems = [name[: -len(suffix)] for name in names]
    for name, stem in zip(names, stems, strict=True):
        if not stem.isdigit():
            raise InputError(folder / name, folder.name, "file name is not a nanosecond timestamp")
    return np.array(sorted(int(stem) for stem in stems), dtype=np.int64)


def _relative_posix(folder: Path, dataset_root: Path) -> str:
    """`folder` relative to `dataset_root`, POSIX, ending in "/" ("" for the root itself), to
    name the files inside it without a Path per file."""
    relative = folder.relative_to(dataset_root).as_posix()
    return "" if relative == "." else f"{relative}/"


def nearest(sorted_ns: np.ndarray, query_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest entry of `sorted_ns` per query (earlier on ties) and |difference|."""
    right = np.clip(np.searchsorted(sorted_ns, query_ns), 1, len(sorted_ns) - 1)
    if len(sorted_ns) == 1:
        return np.zeros(len(query_ns), np.int64), np.abs(query_ns - sorted_ns[0])
    left = right - 1
    take_right = np.abs(sorted_ns[right] - query_ns) < np.abs(query_ns - sorted_ns[left])
    index = np.where(take_right, right, left)
    return index, np.abs(sorted_ns[index] - query_ns)


def poses_at(poses: Poses, query_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """city_from_ego [N, 4, 4] at each query time: the row at that exact timestamp where there
    is one, else interpolated between the rows around it (the nearest row before the first or
    after the last); and which queries had no exact row (bool [N])."""
    stamps = poses.timestamps_ns
    index, gap = nearest(stamps, query_ns)
    matrices = poses.matrices[index].copy()
    inexact = gap != 0
    right = np.searchsorted(stamps, query_ns)
    between = inexact & (right > 0) & (right < len(stamps))
    if between.any():
        lo, hi = right[between] - 1, right[between]
        alpha = (query_ns[between] - stamps[lo]) / (stamps[hi] - stamps[lo])
        t0, t1 = poses.matrices[lo, :3, 3], poses.matrices[hi, :3, 3]
        matrices[between, :3, 3] = t0 + alpha[:, None] * (t1 - t0)
        from scipy.spatial.transform import Rotation, Slerp  # loaded by the conversion only

        rotations = []
        for a, b, w in zip(lo.tolist(), hi.tolist(), alpha.tolist(), strict=True):
            pair = Rotation.from_matrix(poses.matrices[[a, b], :3, :3])
            rotations.append(Slerp([0.0, 1.0], pair)(w).as_matrix())
        matrices[between, :3, :3] = np.array(rotations)
    return matrices, inexact


def pose_frames(log_id: str, poses: Poses, hz: float) -> tuple[list[FrameSpec], list[Discard]]:
    """One frame per 1/hz tick from the first pose to the last, at the nearest pose."""
    period = round(1e9 / hz)
    start, stop = int(poses.timestamps_ns[0]), int(poses.timestamps_ns[-1])
    ticks = np.arange(start, stop + 1, period, dtype=np.int64)
    index, gap = nearest(poses.timestamps_ns, ticks)
    frames: list[FrameSpec] = []
    discards: list[Discard] = []
    used: set[int] = set()  # membership only
    for tick, i, dt in zip(ticks.tolist(), index.tolist(), gap.tolist(), strict=True):
        if dt > POSE_TOLERANCE_NS or i in used:
            discards.append(Discard(f"{log_id}/{tick}", DiscardReason.POSE_GAP))
            continue
        used.add(i)
        frames.append(FrameSpec(int(poses.timestamps_ns[i]), poses.matrices[i].copy(), []))
    return frames, discards


def sensor_frames(
    log_dir: Path, dataset_root: Path, poses: Poses, calibration: Calibration | None
) -> tuple[list[FrameSpec], list[Discard]]:
    """One frame per lidar sweep with a pose and all seven ring-camera images."""
    log_id = log_dir.name
    lidar_dir = log_dir / "sensors" / "lidar"
    sweeps = sensor_timestamps(lidar_dir, ".feather")
    if len(sweeps) == 0:
        raise InputError(lidar_dir, log_id, "no lidar sweeps: the log has not a single frame")
    if calibration is None:
        raise InputError(log_dir / "calibration", log_id, "calibration folder missing")
    missing = [c for c in RING_CAMERAS if c not in calibration.cameras]
    missing += [c for c in RING_CAMERAS if c not in calibration.ego_from_sensor]
    if missing:
        raise InputError(log_dir / "calibration", log_id, f"no calibration for {missing}")
    _, pose_gap = nearest(poses.timestamps_ns, sweeps)
    camera_hits = []
    for camera in RING_CAMERAS:
        folder = log_dir / "sensors" / "cameras" / camera
        stamps = sensor_timestamps(folder, ".jpg")
        if len(stamps) == 0:
            camera_hits.append((camera, None, None, None))
            continue
        index, gap = nearest(stamps, sweeps)
        image_pose, image_inexact = poses_at(poses, stamps[index])  # at the image's own time
        hits = gap <= CAMERA_TOLERANCE_NS
        camera_hits.append((camera, stamps[index], hits, (image_pose, image_inexact)))
    sweep_pose, sweep_inexact = poses_at(poses, sweeps)
    frames: list[FrameSpec] = []
    discards: list[Discard] = []
    inexact_sweeps = inexact_images = 0
    lidar_prefix = _relative_posix(lidar_dir, dataset_root)
    camera_prefix = {
        c: _relative_posix(log_dir / "sensors" / "cameras" / c, dataset_root) for c in RING_CAMERAS
    }
    for k, sweep in enumerate(sweeps.tolist()):
        sample_id = f"{log_id}/{sweep}"
        if pose_gap[k] > POSE_TOLERANCE_NS:
            discards.append(Discard(sample_id, DiscardReason.POSE_GAP))
            continue
        if any(ok is None or not ok[k] for _, _, ok, _ in camera_hits):
            discards.append(Discard(sample_id, DiscardReason.MISSING_CAMERA))
            continue
        inexact_sweeps += int(sweep_inexact[k])
        records = []
        for camera, stamps, _, (image_pose, image_inexact) in camera_hits:
            inexact_images += int(image_inexact[k])
            stamp = int(stamps[k])
            intrinsics, width, height = calibration.cameras[camera]
            records.append(
                CameraRecord(
                    name=camera,
                    path=f"{camera_prefix[camera]}{stamp}.jpg",
                    timestamp_ns=stamp,
                    width=width,
                    height=height,
                    intrinsics=intrinsics.copy(),
                    cam2ego=calibration.ego_from_sensor[camera].copy(),
                    ego2global=image_pose[k].copy(),
                )
            )
        lidar_path = f"{lidar_prefix}{sweep}.feather"
        frames.append(FrameSpec(sweep, sweep_pose[k].copy(), records, lidar_path))
    if inexact_sweeps or inexact_images:
        LOGGER.warning(
            "log %s: no pose row at the timestamp of %d of %d sweeps and %d of %d images: "
            "their ego poses are interpolated between the pose rows around them",
            log_id,
            inexact_sweeps,
            len(frames),
            inexact_images,
            len(frames) * len(RING_CAMERAS),
        )
    return frames, discards
