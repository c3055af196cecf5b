"""Synthetic road scenes of our own, as cache samples: a road through the ROI with a divider,
two boundaries and an optional pedestrian crossing, at a random heading, offset and curvature.

The MapGR tests, the ablation and the GPU check train on them: cheap, seeded, and with the
structure of a real road (parallel lines, a crossing across them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from mapdata.cache.writer import CacheWriter
from mapdata.geometry import line_parts, roi_box
from mapdata.sample import make_sample
from mapdata.types import GTConfig, MapClass, MapInstance, MapSample

DATASET = "synthetic-roads"


def road_scene(
    rng: np.random.Generator, config: GTConfig, crossing_probability: float = 0.7
) -> list[MapInstance]:
    """One synthetic frame: a road through the ROI, clipped to it, in the GT frame (metres)."""
    heading = rng.uniform(-0.3, 0.3)
    offset = rng.uniform(-3.0, 3.0)
    half_width = rng.uniform(4.5, 7.0)
    curvature = rng.uniform(-0.004, 0.004)
    along = np.linspace(-45.0, 45.0, 91)
    direction = np.array([np.cos(heading), np.sin(heading)])
    normal = np.array([-np.sin(heading), np.cos(heading)])

    def line_at(lateral: float) -> np.ndarray:
        bend = curvature * along**2
        return (along[:, None] * direction) + ((lateral + offset + bend)[:, None] * normal)

    box = roi_box(config.roi)
    instances: list[MapInstance] = []
    for class_id, lateral in (
        (MapClass.BOUNDARY, half_width),
        (MapClass.DIVIDER, 0.0),
        (MapClass.BOUNDARY, -half_width),
    ):
        clipped = shapely.intersection(shapely.LineString(line_at(lateral)), box)
        instances += [MapInstance(class_id, part) for part in line_parts(clipped)]
    if rng.uniform() < crossing_probability:
        station = rng.uniform(-20.0, 20.0)
        centre = station * direction + (offset + curvature * station**2) * normal
        along_half, across_half = 2.0, half_width
        corners = [(-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1)]
        ring = np.array(
            [centre + a * along_half * direction + b * across_half * normal for a, b in corners]
        )
        instances.append(MapInstance(MapClass.PED_CROSSING, ring, closed=True))
    return instances


def road_samples(
    num_samples: int,
    seed: int,
    config: GTConfig,
    split: str = "train",
    crossing_probability: float = 0.7,
    dataset: str = DATASET,
) -> list[MapSample]:
    """`num_samples` road-scene samples, seeded, ten per scene, 0.5 s apart; `dataset` is the
    name they carry (another one lets a test stand in for a dataset's protocol)."""
    rng = np.random.default_rng([seed, num_samples])
    samples = []
    for index in range(num_samples):
        scene = f"road-{seed}-{index // 10:04d}"
        samples.append(
            make_sample(
                sample_id=f"{scene}/{index:06d}",
                dataset=dataset,
                split=split,
                scene_id=scene,
                location="nowhere",
                timestamp_ns=index * 500_000_000,
                ego2global=np.eye(4),
                lidar2ego=None,
                cameras=[],
                instances=road_scene(rng, config, crossing_probability),
                config=config,
            )
        )
    return samples


def write_road_cache(
    out: Path,
    num_samples: int,
    seed: int,
    config: GTConfig,
    split: str = "train",
    crossing_probability: float = 0.7,
    dataset: str = DATASET,
) -> Path:
    """A cache directory of `road_samples` (replaced if it exists)."""
    samples = road_samples(num_samples, seed, config, split, crossing_probability, dataset)
    with CacheWriter(out, config, dataset=dataset, split=split, overwrite=True) as writer:
        for sample in samples:
            writer.add(sample)
    return out
