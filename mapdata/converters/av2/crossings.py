"""AV2 pedestrian crossings (docs/gt_rules.md "Argoverse 2 rules", 2.): merge, then outline.

Neighbouring crossings whose long axes are parallel are merged (a bounding-box test, as an
STRtree query gives); the long axis is the one of shapely 1.8's minimum rotated rectangle,
reproduced operation for operation. Each resulting polygon's counter-clockwise exterior is cut
by the shrunk ROI box and its pieces concatenated into one line. Batched over frames.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely import Polygon

from mapdata.geometry_batch import (
    boxes_touch,
    coords_by_line,
    cut_merge_explode,
    groups,
    pairs_within,
)

PARALLEL_TOLERANCE = 0.01  # 1 - |cos| below this: long axes parallel (about 8 degrees)


def long_axis(geoms: np.ndarray) -> np.ndarray:
    """[N, 2] long axis per geometry: min-area rectangle over convex-hull edges, first min wins.

    Of the rectangle's first two edges (along the winning hull edge, then across it), the
    longer one: the rectangle shapely 1.8's `minimum_rotated_rectangle` built. The arithmetic
    follows that algorithm's operation for operation (unit vectors by sqrt(dx² + dy²), projections
    as a*x + b*y, area as width * height), so float ties, e.g. a triangle's three equal
    rectangles, break the same way. All hulls at once, padded to the longest.
    """
    rings = shapely.get_exterior_ring(shapely.convex_hull(geoms))
    coords, owner = shapely.get_coordinates(rings, return_index=True)
    counts = np.bincount(owner, minlength=len(geoms))
    starts = np.cumsum(counts) - counts
    slot = np.arange(len(owner)) - np.repeat(starts, counts)
    # Pad each ring by repeating its first vertex: extents are unchanged, and the padded
    # zero-length edges get a NaN direction, hence an infinite area that never wins.
    ring = np.repeat(coords[starts][:, None, :], counts.max(), axis=1)
    ring[owner, slot] = coords
    dx, dy = ring[:, 1:, 0] - ring[:, :-1, 0], ring[:, 1:, 1] - ring[:, :-1, 1]  # [G, E]
    with np.errstate(invalid="ignore", divide="ignore"):
        length = np.sqrt(dx**2 + dy**2)
        ux, uy = dx / length, dy / length
    vx, vy = -uy, ux
    x, y = ring[:, None, :, 0], ring[:, None, :, 1]  # [G, 1, P] against [G, E, 1]
    along = ux[..., None] * x + uy[..., None] * y
    across = vx[..., None] * x + vy[..., None] * y
    width = along.max(axis=2) - along.min(axis=2)
    height = across.max(axis=2) - across.min(axis=2)
    area = width * height
    area[np.isnan(area)] = np.inf
    best = np.argmin(area, axis=1)
    g = np.arange(len(geoms))
    w, h = width[g, best], height[g, best]
    use_u = w >= h
    return np.where(
        use_u[:, None],
        np.stack([ux[g, best] * w, uy[g, best] * w], axis=1),
        np.stack([vx[g, best] * h, vy[g, best] * h], axis=1),
    )


def _merge_frame(polys: np.ndarray, i: np.ndarray, j: np.ndarray) -> list:
    """One frame's crossings, each not yet absorbed absorbing its (i, j) partners in order."""
    absorbed = np.zeros(len(polys), bool)
    merged = []
    for k in range(len(polys)):
        if absorbed[k]:
            continue
        result = polys[k]
        for other in j[i == k].tolist():  # later ones, in map order
            if not absorbed[other]:
                result = result.union(polys[other])
                absorbed[other] = True
        merged.append(result)
    return merged


def merge_crossings(polys: np.ndarray, frame_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merged crossings of every frame (sorted by frame), and the frame of each.

    Within a frame, a crossing absorbs every later one whose bounding box touches its own and
    whose long axis is parallel to its own (both axes from the original shapes).
    """
    i, j = pairs_within(frame_of)
    touch = boxes_touch(shapely.bounds(polys), i, j)
    i, j = i[touch], j[touch]
    if len(i):
        involved = np.unique(np.concatenate([i, j]))
        axes = np.zeros((len(polys), 2))
        axes[involved] = long_axis(polys[involved])
        norms = np.linalg.norm(axes, axis=1)
        cos = np.einsum("kd,kd->k", axes[i], axes[j]) / (norms[i] * norms[j])
        parallel = 1.0 - np.abs(cos) < PARALLEL_TOLERANCE
        i, j = i[parallel], j[parallel]
    if len(i) == 0:
        return polys, frame_of
    merging = set(frame_of[i].tolist())  # membership only
    merged, merged_frame = [], []
    for f, span in enumerate(groups(frame_of, int(frame_of[-1]) + 1)):
        if f not in merging:
            merged.extend(polys[span])
            merged_frame.extend([f] * (span.stop - span.start))
            continue
        mine = frame_of[i] == f
        for geom in _merge_frame(polys[span], i[mine] - span.start, j[mine] - span.start):
            merged.append(geom)
            merged_frame.append(f)
    return np.array(merged, dtype=object), np.array(merged_frame)


def crossings_by_frame(
    polys: np.ndarray, frame_of: np.ndarray, count: int, inner: Polygon
) -> list[list[tuple[np.ndarray, bool]]]:
    """Per frame, (line, closed) of each crossing: merged, exterior ccw, cut, concatenated."""
    result: list[list[tuple[np.ndarray, bool]]] = [[] for _ in range(count)]
    if len(polys) == 0:
        return result
    merged, merged_frame = merge_crossings(polys, frame_of)
    polygons, owner = shapely.get_parts(merged, return_index=True)
    polygon_frame = merged_frame[owner]
    exteriors = shapely.get_exterior_ring(shapely.orient_polygons(polygons, exterior_cw=False))
    coords, ring_of = shapely.get_coordinates(exteriors, include_z=True, return_index=True)
    lines, line_owner = cut_merge_explode(shapely.linestrings(coords, indices=ring_of), inner)
    line_coords, spans = coords_by_line(lines)
    for p, pieces in enumerate(groups(line_owner, len(polygons))):
        if pieces.stop > pieces.start:  # several pieces: concatenated in order into one line
            line = line_coords[spans[pieces.start].start : spans[pieces.stop - 1].stop]
            closed = len(line) > 2 and bool((line[0] == line[-1]).all())
            result[polygon_frame[p]].append((line, closed))
    return result
