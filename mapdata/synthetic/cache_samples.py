"""Seeded synthetic MapSamples of realistic size, for the cache's tests and benchmark.

Each sample looks like a real one to the storage layer: smooth polylines with noisy float
mantissas (about 10 dividers, 2 closed crossings and 8 boundaries of ~30 vertices, plus 6
centerlines when the config has class 3), 7 cameras, and the fixed-number points and mask the
core's `make_sample` builds from them. Geometry rules are not the point here; the real GT comes
from the converters.

Centerlines are drawn from a stream spawned off the sample's generator, after everything else:
the three other classes, the poses and every later sample are the same as with the default
three classes (only the config's mask channel count differs).
"""

from __future__ import annotations

import zlib
from dataclasses import replace

import numpy as np

from mapdata.sample import make_sample
from mapdata.types import CameraRecord, GTConfig, MapClass, MapInstance, MapSample

# Dataset-neutral names: the cache layer stores whatever cameras a converter gives it.
CAMERAS = tuple(f"camera_{i}" for i in range(7))
LOCATION = "synthetic"
# Centerlines per sample when the config has class 3 and `counts` gives three classes only.
DEFAULT_CENTERLINES = 6


def _smooth_line(rng: np.random.Generator, roi: tuple[float, ...], vertices: int) -> np.ndarray:
    x_min, y_min, x_max, y_max = roi
    start = rng.uniform((x_min, y_min), (x_max, y_max))
    heading = rng.uniform(-np.pi, np.pi) + np.cumsum(rng.normal(0.0, 0.05, vertices))
    step = rng.uniform(0.5, 2.5)
    steps = np.stack([np.cos(heading), np.sin(heading)], axis=1) * step
    xy = start + np.cumsum(steps, axis=0) - steps[0]
    return np.clip(xy, (x_min, y_min), (x_max, y_max))


def _ring(rng: np.random.Generator, roi: tuple[float, ...], vertices: int) -> np.ndarray:
    x_min, y_min, x_max, y_max = roi
    centre = rng.uniform((x_min + 4, y_min + 4), (x_max - 4, y_max - 4))
    angle = np.linspace(0.0, 2 * np.pi, vertices)
    radius = rng.uniform((1.5, 3.0), (3.0, 8.0))
    turn = rng.uniform(0, np.pi)
    local = np.stack([np.cos(angle) * radius[0], np.sin(angle) * radius[1]], axis=1)
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    xy = local @ rotation.T + centre
    xy[-1] = xy[0]
    return np.clip(xy, (x_min, y_min), (x_max, y_max))


def _calibration(scene_id: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per-scene camera calibration (constant within a log, as in the real datasets)."""
    rng = np.random.default_rng(zlib.crc32(scene_id.encode()))
    calibration = []
    for _ in CAMERAS:
        intrinsics = np.array([[1700.0, 0, 980], [0, 1700.0, 775], [0, 0, 1]])
        intrinsics[:2] += rng.normal(0, 1, (2, 3)) * [[1, 0, 1], [0, 1, 1]]
        ego_from_camera = np.eye(4)
        ego_from_camera[:3, 3] = rng.normal(0, 1, 3)
        calibration.append((intrinsics, ego_from_camera))
    return calibration


def synthetic_sample(
    rng: np.random.Generator,
    config: GTConfig,
    *,
    scene_id: str,
    timestamp_ns: int,
    dataset: str = "synthetic",
    split: str = "val",
    counts: tuple[int, ...] = (10, 2, 8),
    vertices: int = 30,
    with_z: bool = True,
    with_mask: bool = True,
) -> MapSample:
    """One sample with `counts` instances per class id (dividers, crossings, boundaries and,
    for a config with centerlines, optionally centerlines) of about `vertices` vertices.

    A config with centerlines and three counts gets DEFAULT_CENTERLINES centerlines; a
    centerline count for a config without class 3 is a ValueError.
    """
    counts = _class_counts(config, counts)
    centerline_rng = rng.spawn(1)[0] if len(counts) > MapClass.CENTERLINE else None
    instances: list[MapInstance] = []
    for class_id, count in zip(MapClass, counts[: MapClass.CENTERLINE], strict=False):
        for _ in range(count):
            instances.append(_instance(rng, config, class_id, vertices, with_z))
    yaw = rng.uniform(-np.pi, np.pi)
    global_from_ego = np.eye(4)
    global_from_ego[:3, :3] = [
        [np.cos(yaw), -np.sin(yaw), 0],
        [np.sin(yaw), np.cos(yaw), 0],
        [0, 0, 1],
    ]
    global_from_ego[:3, 3] = rng.uniform(-2000, 2000, 3)
    if centerline_rng is not None:
        for _ in range(counts[MapClass.CENTERLINE]):
            instances.append(
                _instance(centerline_rng, config, MapClass.CENTERLINE, vertices, with_z)
            )
    cameras = [
        CameraRecord(
            name,
            f"{split}/{scene_id}/cameras/{name}/{timestamp_ns}.jpg",
            timestamp_ns,
            2048,
            1550,
            intrinsics,
            ego_from_camera,
        )
        for name, (intrinsics, ego_from_camera) in zip(CAMERAS, _calibration(scene_id), strict=True)
    ]
    sample = make_sample(
        sample_id=f"{scene_id}/{timestamp_ns}",
        dataset=dataset,
        split=split,
        scene_id=scene_id,
        location=LOCATION,
        timestamp_ns=int(timestamp_ns),
        ego2global=global_from_ego,
        lidar2ego=None,
        cameras=cameras,
        instances=instances,
        config=config,
    )
    return sample if with_mask else replace(sample, mask=None)


def _class_counts(config: GTConfig, counts: tuple[int, ...]) -> tuple[int, ...]:
    """Instances per class id: three classes, or four when the config has centerlines."""
    counts = tuple(int(c) for c in counts)
    if len(counts) not in (3, 4) or min(counts, default=0) < 0:
        raise ValueError(f"counts must be 3 or 4 non-negative numbers, got {counts}")
    if len(counts) == 4 and counts[MapClass.CENTERLINE] and not config.has_centerline:
        raise ValueError(f"counts {counts} has centerlines but the config's classes do not")
    if config.has_centerline and len(counts) == 3:
        return (*counts, DEFAULT_CENTERLINES)
    return counts if config.has_centerline else counts[: MapClass.CENTERLINE]


def _instance(
    rng: np.random.Generator, config: GTConfig, class_id: MapClass, vertices: int, with_z: bool
) -> MapInstance:
    """One instance of about `vertices` vertices: a closed ring for a crossing, else a line."""
    k = max(2, int(rng.integers(vertices // 2, vertices * 3 // 2 + 1)))
    is_ring = class_id == MapClass.PED_CROSSING
    xy = _ring(rng, config.roi, k) if is_ring else _smooth_line(rng, config.roi, k)
    z = rng.normal(0.0, 0.3) + np.cumsum(rng.normal(0.0, 0.01, k)) if with_z else np.zeros(k)
    if is_ring:
        z[-1] = z[0]
    return MapInstance(class_id, np.column_stack([xy, z]), is_ring)


def synthetic_samples(
    num_samples: int,
    config: GTConfig,
    *,
    seed: int = 0,
    samples_per_scene: int = 50,
    **kwargs: object,
) -> list[MapSample]:
    """`num_samples` samples in scenes of `samples_per_scene` frames at 10 Hz, sorted."""
    rng = np.random.default_rng(seed)
    samples = []
    for i in range(num_samples):
        scene, frame = divmod(i, samples_per_scene)
        stamp = 1_600_000_000_000_000_000 + scene * 10**12 + frame * 100_000_000
        samples.append(
            synthetic_sample(
                rng, config, scene_id=f"scene-{scene:05d}", timestamp_ns=stamp, **kwargs
            )
        )
    return samples


def jittered_samples(
    pool: list[MapSample], num_samples: int, *, seed: int = 0, samples_per_scene: int = 50
) -> list[MapSample]:
    """`num_samples` distinct samples made cheaply from a pool: each copy gets new ids and a
    random sub-metre shift of its geometry (fresh float mantissas); masks are shared."""
    rng = np.random.default_rng(seed)
    shifts = rng.uniform(-0.5, 0.5, (num_samples, 3)) * [1.0, 1.0, 0.1]
    samples = []
    for i in range(num_samples):
        base = pool[i % len(pool)]
        scene, frame = divmod(i, samples_per_scene)
        scene_id = f"scene-{scene:05d}"
        stamp = 1_600_000_000_000_000_000 + scene * 10**12 + frame * 100_000_000
        shift = shifts[i]
        samples.append(
            replace(
                base,
                sample_id=f"{scene_id}/{stamp}",
                scene_id=scene_id,
                timestamp_ns=stamp,
                instance_polyline=[
                    (line.astype(np.float64) + shift).astype(np.float32)
                    for line in base.instance_polyline
                ],
                instance_points=(base.instance_points.astype(np.float64) + shift).astype(
                    np.float32
                ),
            )
        )
    return samples
