"""Small GT caches of synthetic samples and noisy predictions of them, for the protocol,
raster-IoU and by-leakage tests of `evaluate_map`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from mapdata.cache.writer import CacheWriter
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample


def write_job_cache(
    directory: Path,
    config: GTConfig,
    *,
    frames: int = 12,
    seed: int = 0,
    nearest_train_m: Sequence[float | None] | None = None,
    with_mask: bool = True,
) -> list[MapSample]:
    """A cache of `frames` synthetic samples (scenes of 6 frames; masks unless `with_mask` is
    false), with `nearest_train_m` set by hand when given; returns the samples written."""
    samples = synthetic_samples(
        frames,
        config,
        seed=seed,
        samples_per_scene=6,
        counts=(4, 2, 3),
        vertices=12,
        with_mask=with_mask,
    )
    if nearest_train_m is not None:
        samples = [
            replace(s, nearest_train_m=v) for s, v in zip(samples, nearest_train_m, strict=True)
        ]
    with CacheWriter(directory, config, "synthetic", "val", shard_size=5) as writer:
        for sample in samples:
            writer.add(sample)
    return samples


def noisy_predictions(samples: Sequence[MapSample], seed: int = 1) -> dict:
    """Per sample: 0-2 noisy copies of each GT line (noise 0.05-1.2 m; one in ten of another
    class; every other one with half the vertices), one random line, random scores; x, y as
    float32 values (what a predictions file stores)."""
    rng = np.random.default_rng(seed)
    pred = {}
    for sample in samples:
        classes, scores, lines = [], [], []
        num_classes = max(3, int(np.max(sample.instance_class, initial=0)) + 1)
        for class_id, polyline in zip(sample.instance_class, sample.instance_polyline, strict=True):
            xy = np.asarray(polyline, np.float64)[:, :2]
            for _ in range(int(rng.integers(0, 3))):
                noisy = xy + rng.normal(0.0, rng.uniform(0.05, 1.2), xy.shape)
                if rng.random() < 0.5 and len(noisy) >= 4:
                    noisy = noisy[::2]
                wrong = rng.random() < 0.1
                classes.append((int(class_id) + 1) % num_classes if wrong else int(class_id))
                scores.append(rng.random())
                lines.append(noisy)
        classes.append(int(rng.integers(0, 3)))
        scores.append(rng.random())
        lines.append(rng.uniform(-15.0, 15.0, (5, 2)))
        pred[sample.sample_id] = (
            np.array(classes, np.int8),
            np.array(scores, np.float32).astype(np.float64),
            [np.asarray(line, np.float32).astype(np.float64) for line in lines],
        )
    return pred
