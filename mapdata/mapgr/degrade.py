"""A degraded copy of the cached BEV mask: the default input of the raster BEV encoder.

Drops whole instances and single pixels, jitters the pose a little, blurs and adds noise, so
that recovering the vectorized map from it is a real learning problem that runs on the cached
GT alone. All randomness comes from an explicit `torch.Generator` (drawn on the CPU, so the
same seed gives the same degradation on any device).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from mapdata.mapgr.run_config import DegradeConfig


def degrade_masks(
    mask: torch.Tensor,
    classes: torch.Tensor,
    points: torch.Tensor,
    roi: tuple[float, float, float, float],
    config: DegradeConfig,
    generator: torch.Generator,
) -> torch.Tensor:
    """Degrade a batch of masks [B, C, H, W] (0/1 float); classes and points are the GT.

    classes [B, N] (-1 padded) and the normalized points [B, N, num_points, >=2] (x, y in
    [0, 1]) locate the instances that instance dropout erases: in the instance's class channel
    (or the single channel of a merged mask) the pixels within 2 px of its polyline are cleared.
    """
    out = mask.clone()
    if config.instance_dropout > 0:
        out = _drop_instances(out, classes, points, config.instance_dropout, generator)
    if config.pixel_dropout > 0:
        keep = _rand(generator, out.shape, out) >= config.pixel_dropout
        out = out * keep.to(out.dtype)
    if config.jitter_metres > 0 or config.jitter_degrees > 0:
        out = _jitter_pose(out, roi, config.jitter_metres, config.jitter_degrees, generator)
    if config.blur_sigma_px > 0:
        out = _blur(out, config.blur_sigma_px)
    if config.noise_std > 0:
        out = out + config.noise_std * _randn(generator, out.shape, out)
    return out.clamp(0.0, 1.0)


def _rand(generator: torch.Generator, shape: torch.Size, like: torch.Tensor) -> torch.Tensor:
    return torch.rand(shape, generator=generator).to(device=like.device, dtype=like.dtype)


def _randn(generator: torch.Generator, shape: torch.Size, like: torch.Tensor) -> torch.Tensor:
    return torch.randn(shape, generator=generator).to(device=like.device, dtype=like.dtype)


# Instance dropout clears the pixels within this many pixels (Chebyshev) of the polyline.
_DROP_RADIUS_PX = 2
# Polylines are sampled this densely (pixels) to find the pixels they cross.
_DROP_SAMPLE_PX = 0.5


def _drop_instances(
    mask: torch.Tensor,
    classes: torch.Tensor,
    points: torch.Tensor,
    probability: float,
    generator: torch.Generator,
) -> torch.Tensor:
    """Clear the pixels of a random subset of instances, all of the batch in one pass: each
    dropped polyline is sampled every half pixel, the pixels it crosses are marked in its
    (sample, channel) plane and grown by 2 px (a 5 x 5 max-pool), and those pixels cleared."""
    batch, channels, height, width = mask.shape
    dropped = (_rand(generator, classes.shape, points) < probability) & (classes >= 0)
    if not bool(dropped.any()):
        return mask
    sample_index, instance_index = dropped.nonzero(as_tuple=True)
    lines = points[sample_index, instance_index, :, :2]  # [K, P, 2]
    # GT frame (x forward, y left) normalized -> pixel (u = column, v = row).
    uv = torch.stack([(1.0 - lines[..., 1]) * width, (1.0 - lines[..., 0]) * height], dim=-1)
    dense = _densify(uv, _DROP_SAMPLE_PX)  # [K, S, 2]
    columns = dense[..., 0].floor().long()
    rows = dense[..., 1].floor().long()
    inside = (columns >= 0) & (columns < width) & (rows >= 0) & (rows < height)
    channel = classes[sample_index, instance_index] if channels > 1 else 0 * sample_index
    plane = (sample_index * channels + channel)[:, None].expand_as(rows)
    hits = torch.zeros(batch * channels, height, width, device=mask.device, dtype=mask.dtype)
    hits[plane[inside], rows[inside], columns[inside]] = 1.0
    size = 2 * _DROP_RADIUS_PX + 1
    near = F.max_pool2d(hits[:, None], size, stride=1, padding=_DROP_RADIUS_PX)[:, 0] > 0
    cleared = mask.reshape(batch * channels, height, width).masked_fill(near, 0.0)
    return cleared.reshape(batch, channels, height, width)


def _densify(vertices: torch.Tensor, spacing: float) -> torch.Tensor:
    """Points along each polyline [K, V, 2] at most `spacing` apart (the same count for all)."""
    start, end = vertices[:, :-1], vertices[:, 1:]  # [K, V-1, 2]
    longest = float((end - start).norm(dim=-1).max()) if start.numel() else 0.0
    steps = max(1, math.ceil(longest / spacing))
    t = torch.linspace(0.0, 1.0, steps + 1, device=vertices.device, dtype=vertices.dtype)
    along = start[:, :, None] + t[None, None, :, None] * (end - start)[:, :, None]
    return along.reshape(vertices.shape[0], -1, 2)


def _jitter_pose(
    mask: torch.Tensor,
    roi: tuple[float, float, float, float],
    metres: float,
    degrees: float,
    generator: torch.Generator,
) -> torch.Tensor:
    """Resample each mask as seen from a slightly moved and turned ego (rigid, in metres)."""
    batch = mask.shape[0]
    x_min, y_min, x_max, y_max = roi
    half_x, half_y = (x_max - x_min) / 2, (y_max - y_min) / 2
    shift = (torch.rand(batch, 2, generator=generator) * 2 - 1) * metres
    angle = (torch.rand(batch, generator=generator) * 2 - 1) * math.radians(degrees)
    cos, sin = torch.cos(angle), torch.sin(angle)
    # grid_sample coordinates: gx along columns (= -y / half_y), gy along rows (= -x / half_x).
    # Rotating the metric point (x, y) and shifting it, written in those coordinates:
    theta = torch.zeros(batch, 2, 3)
    theta[:, 0, 0] = cos
    theta[:, 0, 1] = sin * half_x / half_y
    theta[:, 0, 2] = -shift[:, 1] / half_y
    theta[:, 1, 0] = -sin * half_y / half_x
    theta[:, 1, 1] = cos
    theta[:, 1, 2] = -shift[:, 0] / half_x
    theta = theta.to(device=mask.device, dtype=mask.dtype)
    grid = F.affine_grid(theta, list(mask.shape), align_corners=False)
    return F.grid_sample(mask, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def _blur(mask: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur, each channel on its own."""
    radius = max(1, math.ceil(2 * sigma))
    offsets = torch.arange(-radius, radius + 1, dtype=mask.dtype, device=mask.device)
    kernel = torch.exp(-0.5 * (offsets / sigma) ** 2)
    kernel = kernel / kernel.sum()
    channels = mask.shape[1]
    horizontal = kernel.view(1, 1, 1, -1).expand(channels, 1, 1, -1)
    vertical = kernel.view(1, 1, -1, 1).expand(channels, 1, -1, 1)
    out = F.conv2d(mask, horizontal, padding=(0, radius), groups=channels)
    return F.conv2d(out, vertical, padding=(radius, 0), groups=channels)
