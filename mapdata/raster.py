"""Multi-class BEV masks (docs/gt_rules.md, "Rasterized BEV masks"): the target of MapGR's GRL.

Row 0 is the front edge (x = x_max) and column 0 the left edge (y = y_max), so the image reads
as a top-down view with the vehicle heading up. Pixel (r, c) covers
x ∈ [x_max − (r+1)·res, x_max − r·res] and y ∈ [y_max − (c+1)·res, y_max − c·res]; lines are
drawn with OpenCV at sub-pixel precision (`shift`), never by truncating coordinates.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import cv2
import numpy as np

from mapdata.types import GTConfig, MapClass

SHIFT_BITS = 4  # OpenCV fixed-point fraction bits: 1/16 px precision
_SCALE = float(1 << SHIFT_BITS)


def to_pixels(points: np.ndarray, config: GTConfig) -> np.ndarray:
    """GT-frame [K, ≥2] points (metres) to continuous OpenCV (col, row) pixel coordinates.

    Integer pixel coordinates are pixel centres, as OpenCV draws them.
    """
    _, _, x_max, y_max = config.roi
    pts = np.asarray(points, dtype=np.float64)
    col = (y_max - pts[:, 1]) / config.resolution - 0.5
    row = (x_max - pts[:, 0]) / config.resolution - 0.5
    return np.stack([col, row], axis=1)


def _fixed_point(points: np.ndarray, config: GTConfig, pad: int = 0) -> np.ndarray:
    """Fixed-point OpenCV (col, row) of [K, ≥2] points, shifted by `pad` px for a padded canvas."""
    _, _, x_max, y_max = config.roi
    scale = _SCALE / config.resolution
    pts = np.asarray(points)
    out = np.empty((len(pts), 2), dtype=np.int32)
    np.rint(
        (y_max - pts[:, 1].astype(np.float64)) * scale + (pad - 0.5) * _SCALE,
        out=out[:, 0],
        casting="unsafe",
    )
    np.rint(
        (x_max - pts[:, 0].astype(np.float64)) * scale + (pad - 0.5) * _SCALE,
        out=out[:, 1],
        casting="unsafe",
    )
    return out


def rasterize(
    classes: Sequence[int] | np.ndarray,
    polylines: Sequence[np.ndarray],
    closed: Sequence[bool] | np.ndarray,
    config: GTConfig,
) -> np.ndarray:
    """uint8 [C, H, W] mask with 0/1 values; channel = class id (or one merged channel), so
    a four-class config (centerlines) has four channels; a class id without a channel in
    `config` is a ValueError.

    Lines are drawn `config.thickness` px wide (a 1-px sub-pixel line widened by a disk).
    Filled crossings are filled after widening, so a fill is exact and its outline is wide.
    Ped crossings are outlines, or filled polygons when `config.fill_ped_crossing` (closed
    rings only; an open crossing piece stays a line).
    """
    if len(polylines) == 0:
        return np.zeros(config.raster_shape, dtype=np.uint8)
    lengths = np.fromiter((len(p) for p in polylines), dtype=np.int64, count=len(polylines))
    flat = np.concatenate([np.asarray(p)[:, :2] for p in polylines])
    return rasterize_flat(classes, flat, lengths, closed, config)


def rasterize_flat(
    classes: Sequence[int] | np.ndarray,
    vertices: np.ndarray,
    lengths: np.ndarray,
    closed: Sequence[bool] | np.ndarray,
    config: GTConfig,
) -> np.ndarray:
    """`rasterize` of polylines given as stacked vertices [sum K, ≥2] and vertex counts."""
    channels, height, width = config.raster_shape
    if len(lengths) == 0:
        return np.zeros((channels, height, width), dtype=np.uint8)
    # Draw into a canvas padded by the widening radius, so widening is a few flat shifts of
    # contiguous memory and lines just outside the ROI still widen into its edge pixels.
    pad = max(1, int(np.ceil((config.thickness - 1) / 2.0)))
    canvas = np.zeros((channels, height + 2 * pad, width + 2 * pad), dtype=np.uint8)
    classes = np.asarray(classes)
    closed = np.asarray(closed, dtype=bool)
    if not config.merged_mask and (classes.min() < 0 or classes.max() >= channels):
        bad = int(classes[(classes < 0) | (classes >= channels)][0])
        raise ValueError(
            f"class id {bad} has no mask channel: the config's classes are {config.classes}"
        )
    # One vectorized transform for all vertices, then slice back into per-instance views.
    ends = np.cumsum(lengths).tolist()
    pixels = _fixed_point(vertices, config, pad)
    channel_of = [0] * len(classes) if config.merged_mask else classes.astype(int).tolist()
    fill_of = (closed & config.fill_ped_crossing & (classes == MapClass.PED_CROSSING)).tolist()
    lines: list[list[np.ndarray]] = [[] for _ in range(channels)]
    fills: list[list[np.ndarray]] = [[] for _ in range(channels)]
    start = 0
    for end, channel, fill in zip(ends, channel_of, fill_of, strict=True):
        curve = pixels[start:end]
        lines[channel].append(curve)
        if fill:
            fills[channel].append(curve)
        start = end
    for channel in range(channels):
        if lines[channel]:
            cv2.polylines(canvas[channel], lines[channel], False, 1, 1, cv2.LINE_8, SHIFT_BITS)
    canvas = widen(canvas, config.thickness)
    for channel in range(channels):
        if fills[channel]:
            cv2.fillPoly(canvas[channel], fills[channel], 1, cv2.LINE_8, SHIFT_BITS)
    return np.ascontiguousarray(canvas[:, pad:-pad, pad:-pad])


@functools.lru_cache(maxsize=16)
def disk_offsets(thickness: int) -> tuple[tuple[int, int], ...]:
    """Pixel offsets (dr, dc) of a disk of radius (thickness − 1) / 2, centre excluded."""
    radius = (thickness - 1) / 2.0
    reach = int(np.ceil(radius))
    return tuple(
        (dr, dc)
        for dr in range(-reach, reach + 1)
        for dc in range(-reach, reach + 1)
        if (dr, dc) != (0, 0) and dr * dr + dc * dc <= radius * radius + 1e-9
    )


def widen(canvas: np.ndarray, thickness: int) -> np.ndarray:
    """Dilate the 1-px lines of a padded [C, H, W] canvas by a disk, to `thickness` px.

    Widening a sub-pixel 1-px line by a disk (rather than OpenCV's thick-line polygons, whose
    round caps overshoot) bounds every lit pixel centre to within thickness/2 + 1 px of the
    line. Even thicknesses use the disk of radius (thickness − 1) / 2 as well. Works on the
    flat buffer: what a shift carries across a row or channel end lands in the padding, which
    must be at least the disk radius wide.
    """
    offsets = disk_offsets(thickness)
    if not offsets:
        return canvas
    width = canvas.shape[2]
    flat = canvas.reshape(-1)
    out = flat.copy()
    for dr, dc in offsets:
        shift = dr * width + dc
        if shift > 0:
            out[shift:] |= flat[:-shift]
        else:
            out[:shift] |= flat[-shift:]
    return out.reshape(canvas.shape)
