"""Arc-length resampling of many polylines at once, for the Chamfer-AP evaluation.

The evaluation resamples GT and predicted lines to 100 points equally spaced by arc length,
endpoints included (as the baseline does with shapely's `interpolate`), and compares the point
sets. The arc length is always the 2D one (x, y); a z column, when asked for, is interpolated
along it, as shapely (GEOS) does for 3D lines in the baseline's AV2 3D protocol. This is one
vectorized numpy pass over all vertices of a batch: no loop over lines or points. Unlike the
training GT's `mapdata.resample`, points are not clamped to the ROI, the input may be flat
(vertices end to end, as read from Parquet) and the coordinates come back as separate
contiguous arrays, the layout the Chamfer kernels want; it is about 3x faster on this job.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

EVAL_NUM_POINTS = 100


def resample_polylines(
    polylines: Sequence[np.ndarray], num_points: int = EVAL_NUM_POINTS
) -> np.ndarray:
    """Resample each [K_i >= 2, >= 2] polyline (x, y used) to float64 [N, num_points, 2].

    Point m of a line of length L lies at arc length m * (L / (num_points - 1)); the first and
    last points are the line's own endpoints. A zero-length line gives num_points copies of its
    first vertex. Callers validate (>= 2 finite vertices); this function assumes it.
    """
    if len(polylines) == 0:
        return np.zeros((0, num_points, 2), np.float64)
    counts = np.fromiter((len(p) for p in polylines), np.int64, len(polylines))
    vertices = np.concatenate([np.asarray(p, np.float64)[:, :2] for p in polylines])
    return resample_flat(vertices, counts, num_points)


def resample_flat(vertices: np.ndarray, counts: np.ndarray, num_points: int) -> np.ndarray:
    """`resample_polylines` of lines stored end to end: vertices [T, 2], counts [N] (each >= 2)."""
    x, y = resample_flat_xy(vertices, counts, num_points)
    return np.stack([x, y], axis=2)


def resample_flat_xy(
    vertices: np.ndarray, counts: np.ndarray, num_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """`resample_flat` as two contiguous float64 [N, num_points] arrays, x and y."""
    x, y = resample_flat_coordinates(vertices, counts, num_points, 2)
    return x, y


def resample_flat_coordinates(
    vertices: np.ndarray, counts: np.ndarray, num_points: int, dims: int
) -> tuple[np.ndarray, ...]:
    """The first `dims` (2 or 3) coordinates of lines stored end to end (vertices [T, >= dims],
    counts [N], each >= 2), resampled by 2D arc length: `dims` contiguous float64
    [N, num_points] arrays (x, y, then z interpolated along the 2D arc)."""
    if num_points < 2:
        raise ValueError(f"num_points must be >= 2, got {num_points}")
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    if len(counts) == 0:
        return tuple(np.zeros((0, num_points)) for _ in range(dims))
    vertices = np.asarray(vertices, np.float64)
    counts = np.asarray(counts, np.int64)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    ends = starts + counts - 1  # index of each line's last vertex
    line_of_vertex = np.repeat(np.arange(len(counts)), counts)

    # Step j goes from vertex j to j + 1; a line's last vertex gets a zero step (padded at the
    # end), so its point is the vertex itself.
    vx = np.ascontiguousarray(vertices[:, 0])
    vy = np.ascontiguousarray(vertices[:, 1])
    step_x = np.append(np.diff(vx), 0.0)
    step_y = np.append(np.diff(vy), 0.0)
    step_x[ends] = 0.0
    step_y[ends] = 0.0
    lengths = np.hypot(step_x, step_y)
    # Arc length from each line's own start. The step out of a line subtracts that line's
    # length, so the running sum restarts near 0 and keeps per-line (not batch-wide) precision.
    restart = lengths.copy()
    restart[ends] = -np.add.reduceat(lengths, starts)
    arc = np.concatenate(([0.0], np.cumsum(restart[:-1])))
    arc -= arc[starts][line_of_vertex]

    total = arc[ends]
    spacing = total / (num_points - 1)
    # Targets before vertex j: #{m : m * spacing < arc[j]}; step j holds the difference of
    # neighbours; a line's last vertex holds its last target (m = num_points - 1).
    with np.errstate(divide="ignore", invalid="ignore"):
        before = np.ceil(arc / spacing[line_of_vertex])
    # A line so short that its spacing underflows to 0 is treated as a point (no NaN targets).
    before = np.where(spacing[line_of_vertex] > 0.0, before, 0.0)
    # A line of zero 2D length puts every target on its first vertex (all its vertices share
    # x and y; z is the first vertex's, as shapely's `interpolate` gives).
    before = np.where(total[line_of_vertex] > 0.0, before, num_points - 1)
    before = np.clip(before, 0, num_points - 1).astype(np.int64)
    before[starts] = 0
    before[ends] = num_points - 1
    per_vertex = np.empty_like(before)
    per_vertex[:-1] = before[1:] - before[:-1]
    per_vertex[ends] = 1
    step = np.repeat(np.arange(len(vertices)), per_vertex)

    # On step j, a point at arc length t is vertex j + (t - arc[j]) * slope[j], with slope the
    # step per metre of arc (0 on zero-length steps and at a line's last vertex).
    moving = lengths > 0.0
    safe_length = np.where(moving, lengths, 1.0)
    target = (np.arange(num_points)[None, :] * spacing[:, None]).ravel()
    shape = (len(counts), num_points)
    coordinates = [vx, vy]
    steps = [step_x, step_y]
    if dims == 3:
        vz = np.ascontiguousarray(vertices[:, 2])
        step_z = np.append(np.diff(vz), 0.0)
        step_z[ends] = 0.0
        coordinates.append(vz)
        steps.append(step_z)
    # Exact endpoints, even for tiny lines (a zero-length line's last point is its first).
    # x and y end on the last vertex (a length that underflows to 0 still has its own ends); z
    # of a zero-length line stays the first vertex's, as shapely's `interpolate` gives.
    last_z = np.where(total > 0.0, ends, starts)
    resampled = []
    for axis, (coordinate, delta) in enumerate(zip(coordinates, steps, strict=True)):
        slope = np.where(moving, delta / safe_length, 0.0)
        offset = coordinate - arc * slope
        values = (offset[step] + target * slope[step]).reshape(shape)
        values[:, 0] = coordinate[starts]
        values[:, -1] = coordinate[last_z if axis == 2 else ends]
        resampled.append(values)
    return tuple(resampled)
