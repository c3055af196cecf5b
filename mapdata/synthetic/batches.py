"""Synthetic collated batches in the exact layout of `mapdata.cache.torch.collate_samples`,
for model checks that need no cache (straight open lines; orderings forward and reversed)."""

from __future__ import annotations

import torch

from mapdata.types import PAD_VALUE


def synthetic_batch(
    batch_size: int = 2,
    max_instances: int = 3,
    num_points: int = 6,
    mask_shape: tuple[int, int] = (40, 20),
    seed: int = 0,
) -> dict[str, object]:
    """Sample b holds b + 1 instances (capped at max_instances); the rest is padding."""
    generator = torch.Generator().manual_seed(seed)
    num_orderings = num_points - 1
    classes = torch.full((batch_size, max_instances), -1, dtype=torch.int64)
    valid = torch.zeros(batch_size, max_instances, dtype=torch.bool)
    points = torch.zeros(batch_size, max_instances, num_points, 2)
    orderings = torch.full((batch_size, max_instances, num_orderings, num_points, 2), PAD_VALUE)
    ordering_valid = torch.zeros(batch_size, max_instances, num_orderings, dtype=torch.bool)
    t = torch.linspace(0, 1, num_points)[:, None]
    for b in range(batch_size):
        for n in range(min(b + 1, max_instances)):
            start, end = torch.rand(2, 2, generator=generator) * 0.8 + 0.1
            line = start + t * (end - start)
            classes[b, n] = n % 3
            valid[b, n] = True
            points[b, n] = line
            orderings[b, n, 0] = line
            orderings[b, n, 1] = line.flip(0)
            ordering_valid[b, n, :2] = True
    mask = (torch.rand(batch_size, 3, *mask_shape, generator=generator) > 0.9).float()
    return {
        "sample_id": [f"s{b}" for b in range(batch_size)],
        "classes": classes,
        "instance_valid": valid,
        "points": points,
        "orderings": orderings,
        "ordering_valid": ordering_valid,
        "mask": mask,
    }
