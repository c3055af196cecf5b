"""AV2 map instances (docs/gt_rules.md "Argoverse 2 rules") for all frames of a log, batched.

Geometry is clipped in 2D in the city frame, then every vertex is moved with the full SE(3)
inverse of city_from_ego, so z is the map's height relative to the ego. Instances come out as
dividers, then ped crossings, then boundaries, then (when the config has them) centerlines, each
in the order the rules give them.

Each shapely step is one vectorized call over all frames of the log, so per-call overhead is
paid once per log, not once per frame. Every frame's computation sees exactly the inputs it
would see alone (same coordinates, same order, one SE(3) product per frame), so a frame's
result does not depend on the batch it is in (a test checks it).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import numpy as np
import shapely
from shapely import Polygon

from mapdata.converters.av2.crossings import crossings_by_frame
from mapdata.converters.av2.index import LogIndex
from mapdata.converters.lane_graph import PathLimitError
from mapdata.errors import InputError, MapDataError
from mapdata.geometry import Frame, roi_box
from mapdata.geometry_batch import (
    POLYGON,
    ROI_MARGIN,
    Roi,
    boxes_touch,
    closed_lines,
    coords_by_line,
    cut_merge_explode,
    groups,
    line_parts,
    move,
    pairs_within,
)
from mapdata.types import GTConfig, MapClass, MapInstance

DEDUP_BUFFER_M = 1.0
DEDUP_IOU = 0.9
IOU_BOUND_MARGIN = 1e-6  # relative slack of the IoU upper bound that prunes dedup candidates
# Line pairs one frame's de-duplication may compare (448 lines; the real fixtures' frames have
# at most 18 centerline paths): the work grows with the square of the lines, so a lane graph whose
# paths stay under the path bound can still ask for hours and tens of GiB.
MAX_DEDUP_PAIRS = 100_000


class DedupLimitError(MapDataError):
    """A frame has more lines than its de-duplication may compare pairwise (`frame`: which
    frame of the batch)."""

    def __init__(self, frame: int, lines: int) -> None:
        self.frame = frame
        pairs = lines * (lines - 1) // 2
        super().__init__(
            f"{lines} lines to de-duplicate would compare {pairs} pairs, more than "
            f"{MAX_DEDUP_PAIRS} (MAX_DEDUP_PAIRS)"
        )


def ego_from_city(city_from_ego: np.ndarray) -> np.ndarray:
    """ego_from_city computed as av2's `SE3.inverse` does (R^T, R^T·(-t)), bit for bit."""
    rotation_t = city_from_ego[:3, :3].T
    inverse = np.eye(4)
    inverse[:3, :3] = rotation_t
    inverse[:3, 3] = rotation_t.dot(-city_from_ego[:3, 3])
    return inverse


@functools.lru_cache(maxsize=8)
def _inner_box(roi: Roi) -> Polygon:
    return roi_box(roi, margin=-ROI_MARGIN)


# ----------------------------------------------------------------------------- chains
def _frame_error(
    index: LogIndex, frame_ids: Sequence[str] | None, f: int, error: MapDataError
) -> InputError:
    """`error` of frame f as an InputError naming the log's map archive, the log and frame."""
    frame = frame_ids[f] if frame_ids is not None else f"frame {f}"
    log_map = index.log_map
    return InputError(log_map.path, f"{log_map.log_id} {frame}", str(error))


def _chain_paths(
    chains: Callable[[np.ndarray], np.ndarray],
    lanes_by_frame: list[np.ndarray],
    index: LogIndex,
    frame_ids: Sequence[str] | None,
) -> list[np.ndarray]:
    """`chains(lanes)` per frame; a frame past the lane graph's path bound is an InputError."""
    paths = []
    for f, lanes in enumerate(lanes_by_frame):
        try:
            paths.append(chains(lanes))
        except PathLimitError as error:
            raise _frame_error(index, frame_ids, f, error) from error
    return paths


def _clip_move_dedup_named(
    paths: list[np.ndarray],
    patches: np.ndarray,
    inverses: np.ndarray,
    index: LogIndex,
    frame_ids: Sequence[str] | None,
) -> list[list[np.ndarray]]:
    """`_clip_move_dedup`; a frame past the de-duplication's bound is an InputError."""
    try:
        return _clip_move_dedup(paths, patches, inverses)
    except DedupLimitError as error:
        raise _frame_error(index, frame_ids, error.frame, error) from error


def _iou_may_reach(
    bounds: np.ndarray, areas: np.ndarray, i: np.ndarray, j: np.ndarray, threshold: float
) -> np.ndarray:
    """Whether shapes i and j could have IoU >= threshold: False only where provably not.

    The intersection is at most the smaller area and the area of the boxes' overlap, and IoU
    grows with the intersection, so that bound caps it. The margin absorbs float noise in
    GEOS's areas: a pair left out here would have failed the exact test anyway.
    """
    width = np.minimum(bounds[i, 2], bounds[j, 2]) - np.maximum(bounds[i, 0], bounds[j, 0])
    height = np.minimum(bounds[i, 3], bounds[j, 3]) - np.maximum(bounds[i, 1], bounds[j, 1])
    cap = np.minimum(np.minimum(areas[i], areas[j]), np.maximum(width, 0) * np.maximum(height, 0))
    union = areas[i] + areas[j] - cap
    with np.errstate(invalid="ignore", divide="ignore"):
        upper = np.where(union > 0, cap / union, 0.0)
    return upper >= threshold * (1.0 - IOU_BOUND_MARGIN)


def _clip_move_dedup(
    paths: list[np.ndarray], patches: np.ndarray, inverses: np.ndarray
) -> list[list[np.ndarray]]:
    """Chains (city-frame LineStrings per frame) clipped, moved to the ego frame, de-duplicated.

    Each part of a clipped chain is a line; a later line whose 1 m buffer has IoU >= 0.9 with an
    already kept one of its frame is dropped (docs/gt_rules.md, "Argoverse 2 rules" 1 and 4). A
    frame with more than `MAX_DEDUP_PAIRS` pairs of lines raises `DedupLimitError` before any pair
    is made; the pairs are made and tested a run of frames at a time, at most that many per run.
    """
    path_frame = np.repeat(np.arange(len(paths)), [len(p) for p in paths])
    result: list[list[np.ndarray]] = [[] for _ in paths]
    if len(path_frame) == 0:
        return result
    cut = shapely.intersection(np.concatenate(paths), patches[path_frame])
    lines, owner = line_parts(cut)
    line_frame = path_frame[owner]
    lines_per_frame = np.bincount(line_frame, minlength=len(paths))
    pairs_per_frame = lines_per_frame * (lines_per_frame - 1) // 2
    over = np.flatnonzero(pairs_per_frame > MAX_DEDUP_PAIRS)
    if len(over):
        raise DedupLimitError(int(over[0]), int(lines_per_frame[over[0]]))
    coords, line_of = shapely.get_coordinates(lines, include_z=True, return_index=True)
    moved = move(coords, line_frame[line_of], inverses)
    rows = groups(line_of, len(lines))
    buffers = shapely.buffer(
        shapely.linestrings(moved[:, :2], indices=line_of),
        DEDUP_BUFFER_M,
        cap_style="flat",
        join_style="mitre",
    )
    bounds = shapely.bounds(buffers)
    areas = shapely.area(buffers)
    removed = np.zeros(len(lines), bool)
    first_line = np.searchsorted(line_frame, np.arange(len(paths) + 1))
    for start, stop in _frame_runs(pairs_per_frame, MAX_DEDUP_PAIRS):
        lo, hi = first_line[start], first_line[stop]
        i, j = pairs_within(line_frame[lo:hi])
        _mark_duplicates(buffers, bounds, areas, i + lo, j + lo, removed)
    for f, span in enumerate(groups(line_frame, len(paths))):
        result[f] = [moved[rows[k]] for k in range(span.start, span.stop) if not removed[k]]
    return result


def _frame_runs(pairs_per_frame: np.ndarray, bound: int) -> list[tuple[int, int]]:
    """Consecutive frame ranges [start, stop) covering the frames, each of at most `bound`
    pairs (or one frame)."""
    runs: list[tuple[int, int]] = []
    start, total = 0, 0
    for f, pairs in enumerate(pairs_per_frame.tolist()):
        if total + pairs > bound and f > start:
            runs.append((start, f))
            start, total = f, 0
        total += pairs
    runs.append((start, len(pairs_per_frame)))
    return runs


def _mark_duplicates(
    buffers: np.ndarray,
    bounds: np.ndarray,
    areas: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
    removed: np.ndarray,
) -> None:
    """Mark in `removed` each line b of the (a, b) pairs (sorted, a < b, one frame each) whose
    buffer has IoU >= 0.9 with a line a that is kept."""
    # Candidate duplicates: pairs whose buffers' boxes touch, and whose IoU can reach the
    # threshold at all (checked before any polygon intersection).
    touch = boxes_touch(bounds, i, j)
    i, j = i[touch], j[touch]
    possible = _iou_may_reach(bounds, areas, i, j, DEDUP_IOU)
    i, j = i[possible], j[possible]
    if not len(i):
        return
    inter = shapely.area(shapely.intersection(buffers[i], buffers[j]))
    union = areas[i] + areas[j] - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    duplicate = iou >= DEDUP_IOU
    for a, b in zip(i[duplicate].tolist(), j[duplicate].tolist(), strict=True):
        if not removed[a]:  # pairs sorted by (a, b): a's fate is settled, a is kept
            removed[b] = True


# ----------------------------------------------------------------------------- polygons
def _clip_polygons(
    polygons: np.ndarray, frame_of: np.ndarray, patches: np.ndarray, inverses: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each (record, frame) polygon clipped to its frame's patch, moved to the ego frame.

    Returns MultiPolygons of the pairs that kept a valid piece, and the pair index of each.
    """
    if len(polygons) == 0:
        return np.zeros(0, object), np.zeros(0, np.int64)
    # Disjoint pairs (boxes touch, shapes do not) would clip to nothing: skip them cheaply.
    shapely.prepare(patches)
    meets = shapely.intersects(patches[frame_of], polygons)
    polygons, frame_of, pair = polygons[meets], frame_of[meets], np.flatnonzero(meets)
    clipped = shapely.intersection(polygons, patches[frame_of])
    pieces, owner = shapely.get_parts(clipped, return_index=True)
    keep = (shapely.get_type_id(pieces) == POLYGON) & ~shapely.is_empty(pieces)
    pieces, owner = pieces[keep], owner[keep]
    coords, piece_of = shapely.get_coordinates(pieces, include_z=True, return_index=True)
    moved_coords = move(coords, frame_of[owner][piece_of], inverses)
    moved = shapely.set_coordinates(pieces.copy(), moved_coords)
    keep = shapely.is_valid(moved)  # a rigid move keeps validity up to float noise: check
    moved, owner = moved[keep], owner[keep]
    if len(moved) == 0:
        return np.zeros(0, object), np.zeros(0, np.int64)
    owners, contiguous = np.unique(owner, return_inverse=True)
    return shapely.multipolygons(moved, indices=contiguous), pair[owners]


def _outlines(unions: np.ndarray, inner: Polygon) -> list[list[tuple[np.ndarray, bool]]]:
    """Per union: exteriors clockwise then holes counter-clockwise, cut, line-merged, exploded.

    The vectorized form of `mapdata.geometry.polygon_outlines(union, inner, exterior_cw=True)`
    for many unions at once (exteriors of all polygons first, then all holes).
    """
    result: list[list[tuple[np.ndarray, bool]]] = [[] for _ in unions]
    polygons, union_of = shapely.get_parts(unions, return_index=True)
    keep = (shapely.get_type_id(polygons) == POLYGON) & ~shapely.is_empty(polygons)
    polygons, union_of = polygons[keep], union_of[keep]
    if len(polygons) == 0:
        return result
    rings, polygon_of = shapely.get_rings(
        shapely.orient_polygons(polygons, exterior_cw=True), return_index=True
    )
    is_hole = np.ones(len(rings), bool)
    is_hole[np.searchsorted(polygon_of, np.arange(len(polygons)))] = False
    ring_union = union_of[polygon_of]
    order = np.lexsort((np.arange(len(rings)), is_hole, ring_union))
    rings, ring_union = rings[order], ring_union[order]
    coords, ring_of = shapely.get_coordinates(rings, include_z=True, return_index=True)
    lines, owner = cut_merge_explode(shapely.linestrings(coords, indices=ring_of), inner)
    line_coords, spans = coords_by_line(lines)
    closed = closed_lines(line_coords, spans).tolist()
    for k, span in enumerate(spans):
        result[ring_union[owner[k]]].append((line_coords[span], closed[k]))
    return result


def _boundaries(polys: np.ndarray, frame_of: np.ndarray, count: int, inner: Polygon) -> list:
    if len(polys) == 0:
        return [[] for _ in range(count)]
    spans = groups(frame_of, count)
    width = max(span.stop - span.start for span in spans)
    table = np.full((count, width), None, dtype=object)
    for f, span in enumerate(spans):
        table[f, : span.stop - span.start] = polys[span]
    return _outlines(shapely.union_all(table, axis=1), inner)


# ----------------------------------------------------------------------------- all frames
def _patches(poses: np.ndarray, roi: tuple[float, float, float, float]) -> np.ndarray:
    """`Frame.from_pose(pose, "ego").patch(roi)` for every pose: the core's corners, one call."""
    x_min, y_min, x_max, y_max = roi
    corners = np.array([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max]])
    rings = [Frame.from_pose(pose, origin="ego").to_global_xy(corners) for pose in poses]
    return shapely.polygons(np.array(rings))


def log_instances(
    index: LogIndex,
    poses: np.ndarray,
    config: GTConfig,
    frame_ids: Sequence[str] | None = None,
) -> list[list[MapInstance]]:
    """Map instances of every frame (city_from_ego [F, 4, 4]), in class order (docs/gt_rules.md).

    `frame_ids` name the frames in errors (a frame past the lane graph's path bound).
    """
    count = len(poses)
    if count == 0:
        return []
    patches = _patches(poses, config.roi)
    inverses = np.array([ego_from_city(pose) for pose in poses])
    inner = _inner_box(config.roi)
    near = index.nearby_many(patches)
    polys, pair = _clip_polygons(
        near.polygons, near.polygon_frame, patches, inverses
    )  # crossings and drivable areas in one pass
    frame_of = near.polygon_frame[pair]
    is_crossing = near.polygon_is_crossing[pair]
    lanes = near.lanes_by_frame
    divider_chains = _chain_paths(index.divider_paths, lanes, index, frame_ids)
    dividers = _clip_move_dedup_named(divider_chains, patches, inverses, index, frame_ids)
    crossings = crossings_by_frame(polys[is_crossing], frame_of[is_crossing], count, inner)
    boundaries = _boundaries(polys[~is_crossing], frame_of[~is_crossing], count, inner)
    centerlines: list[list[np.ndarray]] = [[] for _ in range(count)]
    if config.has_centerline:
        centerline_chains = _chain_paths(index.centerline_paths, lanes, index, frame_ids)
        centerlines = _clip_move_dedup_named(centerline_chains, patches, inverses, index, frame_ids)
    return [
        [MapInstance(MapClass.DIVIDER, line, False) for line in dividers[f]]
        + [MapInstance(MapClass.PED_CROSSING, line, closed) for line, closed in crossings[f]]
        + [MapInstance(MapClass.BOUNDARY, line, closed) for line, closed in boundaries[f]]
        + [MapInstance(MapClass.CENTERLINE, line, False) for line in centerlines[f]]
        for f in range(count)
    ]
