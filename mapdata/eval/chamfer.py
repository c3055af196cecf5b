"""Chamfer distance between resampled lines, batched, with cheap lower bounds for pruning.

CD(P, G) = 1/2 (mean_p min_g |p - g| + mean_g min_p |p - g|) (docs/gt_rules.md, "Evaluation").
Lines are given as contiguous x and y arrays [N, M] (M resampled points each), and z arrays
when the distance is 3D (the AV2 3D protocol); without z every step is the 2D one.

Two ways to compute it for a batch of (P, G) pairs:
- `chamfer_exact`: direct coordinate differences, float64, the literal definition.
- `chamfer_fast`: squared distances as one small matrix product per pair
  (|p|^2 + |g|^2 - 2 p.g), about twice as fast, with a rigorous error bound returned beside
  each value, so that a caller can recompute exactly whenever a decision is within the bound.

Lower bound (`chunk_box_bound`): split each line's points into consecutive chunks and box
each chunk. For p in chunk A_k of P, min_g |p - g| >= min_l dist(A_k, B_l) over the chunk
boxes B_l of G, so the means, and the CD, are at least the chunk-level means. The bounds use
x and y only: a 3D distance is at least the 2D one, so they bound the 3D CD as well.
"""

from __future__ import annotations

import numpy as np

# |fl(d2) - d2| <= 20 eps R^2 for the 4-term dot product below (Higham, gamma_n bounds), where R
# bounds the norm of every point (26 eps R^2 for the 5-term one of 3D points); 32 leaves
# headroom. sqrt turns it into an absolute bound.
_FAST_ERROR_FACTOR = float(np.sqrt(32.0 * np.finfo(np.float64).eps))
_ABSOLUTE_SLACK = 1e-12
_BATCH = 64  # pairs per matrix batch: [64, 100, 100] float64 is 5 MB
NUM_CHUNKS = 10


def chamfer_exact(
    ax: np.ndarray,
    ay: np.ndarray,
    bx: np.ndarray,
    by: np.ndarray,
    az: np.ndarray | None = None,
    bz: np.ndarray | None = None,
) -> np.ndarray:
    """CD of each pair of lines a[k], b[k] ([B, M] x [B, M2] coordinates) -> float64 [B];
    3D when `az` and `bz` are given."""
    result = np.empty(len(ax), np.float64)
    for start in range(0, len(ax), _BATCH):
        part = slice(start, start + _BATCH)
        dx = ax[part, :, None] - bx[part, None, :]
        dy = ay[part, :, None] - by[part, None, :]
        squared = dx * dx + dy * dy
        if az is not None and bz is not None:
            dz = az[part, :, None] - bz[part, None, :]
            squared += dz * dz
        result[part] = _halves(squared)
    return result


def chamfer_fast(
    x_a: np.ndarray,
    y_a: np.ndarray,
    x_b: np.ndarray,
    y_b: np.ndarray,
    index_a: np.ndarray,
    index_b: np.ndarray,
    z_a: np.ndarray | None = None,
    z_b: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """CD of lines a[index_a[k]] and b[index_b[k]], and a bound on its error; 3D when `z_a`
    and `z_b` are given.

    Squared distances come from one [M, 4] x [4, M2] product per pair, rows [x, y, |p|^2, 1]
    against columns [-2x, -2y, 1, |g|^2] ([M, 5] x [5, M2] with z). The true CD lies within
    [value - bound, value + bound].
    """
    three_d = z_a is not None and z_b is not None
    values = np.empty(len(index_a), np.float64)
    radius = np.empty(len(index_a), np.float64)
    for start in range(0, len(index_a), _BATCH):
        part = slice(start, start + _BATCH)
        ax, ay = x_a[index_a[part]], y_a[index_a[part]]
        bx, by = x_b[index_b[part]], y_b[index_b[part]]
        norm_a = ax * ax + ay * ay
        norm_b = bx * bx + by * by
        ones_a, ones_b = np.ones_like(ax), np.ones_like(bx)
        if three_d:
            az, bz = z_a[index_a[part]], z_b[index_b[part]]
            norm_a += az * az
            norm_b += bz * bz
            left = np.stack([ax, ay, az, norm_a, ones_a], axis=2)
            right = np.stack([-2.0 * bx, -2.0 * by, -2.0 * bz, ones_b, norm_b], axis=1)
        else:
            left = np.stack([ax, ay, norm_a, ones_a], axis=2)
            right = np.stack([-2.0 * bx, -2.0 * by, ones_b, norm_b], axis=1)
        values[part] = _halves(np.matmul(left, right))
        radius[part] = np.maximum(norm_a.max(axis=1), norm_b.max(axis=1))
    return values, _FAST_ERROR_FACTOR * np.sqrt(radius) + _ABSOLUTE_SLACK


def _halves(squared: np.ndarray) -> np.ndarray:
    """1/2 (mean of row minima + mean of column minima) of [B, M, M2] squared distances.

    Minima are clamped at 0 (the fast product can round below) before the square root.
    """
    along_a = np.sqrt(np.maximum(squared.min(axis=2), 0.0)).mean(axis=1)
    along_b = np.sqrt(np.maximum(squared.min(axis=1), 0.0)).mean(axis=1)
    return 0.5 * (along_a + along_b)


def chunk_boxes(x: np.ndarray, y: np.ndarray, num_chunks: int = NUM_CHUNKS) -> np.ndarray:
    """Boxes of consecutive point chunks, [N, M] x 2 -> [N, 4, num_chunks].

    Rows are x_min, y_min, x_max, y_max. M must be a multiple of num_chunks (equal chunks
    weigh equally in the bound's means).
    """
    num_lines, num_points = x.shape
    if num_points % num_chunks:
        raise ValueError(f"{num_points} points do not split into {num_chunks} equal chunks")
    shape = (num_lines, num_chunks, num_points // num_chunks)
    boxes = np.empty((num_lines, 4, num_chunks))
    for row, values in ((0, x.reshape(shape)), (1, y.reshape(shape))):
        low, high = boxes[:, row], boxes[:, row + 2]
        low[:] = high[:] = values[:, :, 0]
        for column in range(1, shape[2]):  # elementwise over chunks: faster than min(axis=2)
            np.minimum(low, values[:, :, column], out=low)
            np.maximum(high, values[:, :, column], out=high)
    return boxes


def merge_chunks(chunks: np.ndarray) -> np.ndarray:
    """Boxes of pairs of neighbouring chunks, [N, 4, C] -> [N, 4, C / 2] (C even)."""
    low = np.minimum(chunks[:, :2, 0::2], chunks[:, :2, 1::2])
    high = np.maximum(chunks[:, 2:, 0::2], chunks[:, 2:, 1::2])
    return np.concatenate([low, high], axis=1)


def line_boxes(chunks: np.ndarray) -> np.ndarray:
    """Bounding box of each whole line from its chunk boxes, [N, 4, C] -> [N, 4]."""
    return np.concatenate([chunks[:, :2].min(axis=2), chunks[:, 2:].max(axis=2)], axis=1)


def box_gap(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Distance between paired boxes [B, 4] x [B, 4] -> [B]; a lower bound of every |p - g|."""
    gap_x = np.maximum(boxes_b[:, 0] - boxes_a[:, 2], boxes_a[:, 0] - boxes_b[:, 2])
    gap_y = np.maximum(boxes_b[:, 1] - boxes_a[:, 3], boxes_a[:, 1] - boxes_b[:, 3])
    return np.hypot(np.maximum(gap_x, 0.0), np.maximum(gap_y, 0.0))


def chunk_box_bound(chunks_a: np.ndarray, chunks_b: np.ndarray) -> np.ndarray:
    """Lower bound of the CD of paired lines from their chunk boxes, [B, 4, C] x 2 -> [B]."""
    a = chunks_a[:, :, :, None]
    b = chunks_b[:, :, None, :]
    gap_x = np.maximum(np.maximum(b[:, 0] - a[:, 2], a[:, 0] - b[:, 2]), 0.0)
    gap_y = np.maximum(np.maximum(b[:, 1] - a[:, 3], a[:, 1] - b[:, 3]), 0.0)
    squared = gap_x * gap_x + gap_y * gap_y
    return _halves(squared)
