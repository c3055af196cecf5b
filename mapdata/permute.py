"""Permutation-equivalent orderings of instances (docs/gt_rules.md, "Permutation-equivalent GT").

A line and its reverse are the same element; a closed ring is the same from any start vertex.
Training matches a prediction against the best of these orderings. Fully deterministic.

`permute` is the one-call API. The collate path of the cache uses its two parts directly:
`ring_rotations` (the only part that needs the original vertices) and `fill_orderings`, which
writes every ordering straight into a padded batch array, starting from the cached points.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mapdata.geometry import Roi
from mapdata.resample import ArcTable, resample
from mapdata.types import ORDERINGS, PAD_VALUE, num_orderings


def ring_shifts(num_vertices: int, limit: int) -> np.ndarray:
    """Which rotations of a ring of `num_vertices` distinct vertices to keep, in order.

    All of them when they fit; else `limit` evenly spaced ones, identity first (the FIX of
    docs/gt_rules.md, "Permutation-equivalent GT": the baseline picks them at random).
    """
    if num_vertices <= limit:
        return np.arange(num_vertices)
    return (np.arange(limit) * num_vertices) // limit


def all_ring_shifts(
    num_vertices: np.ndarray, limit: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`ring_shifts` of many rings at once: (ring index, slot, shift) of every kept rotation,
    ring by ring; the rotation in slot k of a ring is `ring_shifts(...)[k]`."""
    num_vertices = np.asarray(num_vertices, dtype=np.int64)
    counts = np.minimum(num_vertices, limit)
    ring = np.repeat(np.arange(len(num_vertices)), counts)
    slot = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    many = num_vertices[ring] > limit
    shift = np.where(many, (slot * num_vertices[ring]) // limit, slot)
    return ring, slot, shift


@dataclass(frozen=True)
class RingRotations:
    """The maptr_v2 orderings of closed rings: `points` [R, num_points, D] (metric, float64,
    clamped to the ROI when one was given), and for each the ring it belongs to (an index into
    the rings it was made from) and its ordering slot. The identity rotation has slot 0."""

    points: np.ndarray
    ring: np.ndarray
    slot: np.ndarray


def ring_rotations(rings: ArcTable, num_points: int, roi: Roi | None = None) -> RingRotations:
    """maptr_v2 rotations of every closed ring of `rings`.

    Each ring is rotated to start at each kept vertex (`ring_shifts`, at most num_points - 1),
    re-closed and resampled. Rotating to start at vertex k and resampling is sampling the
    original ring at arc positions (arc(k) + d) mod length, so one arc-length table serves
    every rotation; a compiled kernel walks each rotation's segments once (the read-time hot
    loop of collate: numpy's per-query searchsorted and gathers cost ~5x more here).
    """
    distinct = rings.lengths - 1
    ring, slot, shift = all_ring_shifts(distinct, num_points - 1)
    start_vertex = (-shift) % distinct[ring]
    dim = rings.vertices.shape[2]
    points = np.empty((len(ring), num_points, dim), dtype=np.float64)
    bounds = np.array([-np.inf, -np.inf, np.inf, np.inf] if roi is None else roi, np.float64)
    _kernel()(
        rings.vertices,
        rings.cumulative,
        rings.lengths,
        ring,
        start_vertex,
        np.linspace(0.0, 1.0, num_points),
        bounds,
        points,
    )
    return RingRotations(points, ring, slot)


def _sample_rotations(
    vertices: np.ndarray,
    cumulative: np.ndarray,
    lengths: np.ndarray,
    ring: np.ndarray,
    start_vertex: np.ndarray,
    fractions: np.ndarray,
    bounds: np.ndarray,
    out: np.ndarray,
) -> None:
    """Rotation m samples ring `ring[m]` at arc start + fraction * length (mod length) from
    its vertex `start_vertex[m]`, fraction by fraction; ends exactly on that vertex; x, y are
    clamped to `bounds` (x_min, y_min, x_max, y_max). Compiled by numba (`_kernel`)."""
    dim = vertices.shape[2]
    count = len(fractions)
    for m in range(len(ring)):
        r = ring[m]
        v = start_vertex[m]
        last = lengths[r] - 2  # the last segment
        total = cumulative[r, last + 1]
        begin = cumulative[r, v]
        segment = v  # v <= last: start vertices are distinct vertices
        for j in range(1, count - 1):
            distance = begin + total * fractions[j]
            if distance >= total:
                distance -= total
            if distance < cumulative[r, segment]:  # wrapped past the ring's first vertex
                segment = 0
            while segment < last and cumulative[r, segment + 1] <= distance:
                segment += 1
            # cumulative[segment] <= distance < cumulative[segment + 1] (or the last
            # segment): t is in [0, 1] by construction.
            length = cumulative[r, segment + 1] - cumulative[r, segment]
            t = (distance - cumulative[r, segment]) / length if length > 0 else 0.0
            for d in range(dim):
                start, end = vertices[r, segment, d], vertices[r, segment + 1, d]
                out[m, j, d] = start * (1.0 - t) + end * t
        for d in range(dim):
            out[m, 0, d] = vertices[r, v, d]
            out[m, count - 1, d] = vertices[r, v, d]
        for j in range(count):
            out[m, j, 0] = min(max(out[m, j, 0], bounds[0]), bounds[2])
            out[m, j, 1] = min(max(out[m, j, 1], bounds[1]), bounds[3])


@functools.cache
def _kernel() -> Callable[..., None]:
    """`_sample_rotations` compiled by numba (imported here, on first use, so that commands
    that never derive orderings do not pay for its import; compiled once, cached on disk)."""
    import numba

    return numba.njit(cache=True, nogil=True)(_sample_rotations)


def fill_orderings(
    orderings: np.ndarray,
    valid: np.ndarray,
    where: np.ndarray,
    forward: np.ndarray,
    closed: np.ndarray,
    mode: str,
    rotations: RingRotations | None = None,
) -> None:
    """Write the orderings of N instances into rows `where` [N] of `orderings` [M, P, n, D]
    (already filled with PAD_VALUE) and set `valid` [M, P].

    `forward` [N, n, D] holds each instance's resampled points (the identity ordering), in the
    output's units. Open lines get [forward, reversed]. Closed rings get, in "full" mode, the
    n - 1 rotations of `forward` and then those of its reverse; in "maptr_v2" mode the
    `rotations` of their original vertices (from `ring_rotations` over the closed instances in
    order, converted to the output's units), with `forward` itself as the identity.
    """
    if mode not in ORDERINGS:
        raise ValueError(f"mode must be one of {ORDERINGS}, got {mode!r}")
    open_rows = np.flatnonzero(~closed)
    targets = where[open_rows]
    orderings[targets, 0] = forward[open_rows]
    orderings[targets, 1] = forward[open_rows, ::-1]
    valid[targets, :2] = True
    closed_rows = np.flatnonzero(closed)
    if not len(closed_rows):
        return
    targets = where[closed_rows]
    if mode == "full":
        rings = forward[closed_rows]
        shifts = np.arange(rings.shape[1] - 1)
        orderings[targets] = np.concatenate(
            [_rotations(rings[:, :-1], shifts), _rotations(rings[:, ::-1][:, :-1], shifts)], 1
        )
        valid[targets] = True
        return
    if rotations is None:
        raise ValueError("maptr_v2 orderings of closed rings need their ring rotations")
    orderings[targets[rotations.ring], rotations.slot] = rotations.points
    valid[targets[rotations.ring], rotations.slot] = True
    orderings[targets, 0] = forward[closed_rows]  # identity: exactly the resampled ring


def _rotations(distinct: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Closed rings [M, S, n + 1, D] from rings of n distinct vertices [M, n, D]: one per shift,
    starting where `np.roll(distinct, s)` starts."""
    n = distinct.shape[1]
    index = (np.arange(n)[None, :] - shifts[:, None]) % n
    rolled = distinct[:, index]
    return np.concatenate([rolled, rolled[:, :, :1]], axis=2)


def permute(
    polylines: Sequence[np.ndarray],
    closed: Sequence[bool] | np.ndarray,
    num_points: int,
    mode: str = "maptr_v2",
    roi: Roi | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Orderings float32 [N, P, num_points, D] and their validity bool [N, P].

    - open line: [forward, reversed] of its resampled points (both modes);
    - closed ring, "maptr_v2": rotations of the original vertices, each re-closed and resampled
      (one direction; at most num_points - 1, evenly spaced when there are more);
    - closed ring, "full": the num_points - 1 rotations of the resampled ring, then those of
      its reverse.
    The identity ordering (the resampled polyline itself) is always first; unused orderings
    are filled with PAD_VALUE and marked invalid. Points are clamped to `roi` when given.
    """
    if mode not in ORDERINGS:
        raise ValueError(f"mode must be one of {ORDERINGS}, got {mode!r}")
    closed = np.asarray(closed, dtype=bool)
    if len(closed) != len(polylines):
        raise ValueError(f"{len(polylines)} polylines but {len(closed)} closed flags")
    count = len(polylines)
    dim = np.asarray(polylines[0]).shape[1] if count else 2
    slots = num_orderings(num_points, mode)
    orderings = np.full((count, slots, num_points, dim), PAD_VALUE, dtype=np.float32)
    valid = np.zeros((count, slots), dtype=bool)
    if count == 0:
        return orderings, valid
    forward = resample(polylines, num_points, roi)
    rotations = None
    if mode == "maptr_v2" and closed.any():
        rings = ArcTable.build([polylines[row] for row in np.flatnonzero(closed)])
        rotations = ring_rotations(rings, num_points, roi)
    fill_orderings(orderings, valid, np.arange(count), forward, closed, mode, rotations)
    return orderings, valid
