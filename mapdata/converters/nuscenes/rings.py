"""Ped-crossing and boundary lines through the baseline's chain (docs/gt_rules.md, nuScenes
rules 2 and 3).

The vertex sequence of a ring (count, order, first vertex) is part of the GT, and GEOS's output
sequence depends on the exact operations and the frame they run in. So the rings are built by
the chain rule 2 states, in the baseline's patch frame (x right, y forward), with its exact
float arithmetic: per record polygon ∩ patch (the patch as the devkit's `get_patch_coord`
builds it), rotation by −angle (degrees) about the patch centre then translation of the centre
to the origin (`shapely.affinity`'s formulas), a Polygon wrapped into a MultiPolygon;
`union_all` (crossings; roads, lanes, then both); exteriors then holes, orientation fixed by
reversing the coordinates; ring ∩ local box grown / shrunk by 0.2 m; `line_merge` (undirected)
of a multi-part cut. Only then the exact axis swap to the GT frame, (x_fwd, y_left) = (y, −x).
Every step is one vectorized shapely call over all samples of a batch (a scene).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from nuscenes.eval.common.utils import quaternion_yaw
from pyquaternion import Quaternion
from shapely import affinity

from mapdata.geometry import Frame
from mapdata.geometry_batch import (
    MULTILINESTRING,
    POLYGON,
    ROI_MARGIN,
    Roi,
    groups,
    line_parts,
)
from mapdata.types import MapClass


@dataclass(frozen=True)
class PatchPose:
    """The baseline's patch of a sample: centre in global coordinates, angle in degrees.

    The patch frame has x to the right and y forward; the GT frame is (x_fwd, y_left) = (y, −x).
    """

    x: float
    y: float
    angle: float

    @classmethod
    def from_records(
        cls, ego_pose: dict, lidar_calibration: dict, origin: str = "lidar"
    ) -> PatchPose:
        """From an ego_pose and the lidar's calibrated_sensor record, with the baseline's
        floats: pyquaternion's rotation matrices, lidar2global = ego2global @ lidar2ego."""
        ego2global = _matrix(ego_pose)
        return cls.from_matrices(ego2global, _matrix(lidar_calibration), origin)

    @classmethod
    def from_matrices(
        cls, ego2global: np.ndarray, lidar2ego: np.ndarray, origin: str = "lidar"
    ) -> PatchPose:
        """The patch at the lidar (the baseline: angle = quaternion_yaw of lidar2global) or at
        the ego (angle = the ego's yaw − 90°, so the patch frame is again x right, y forward)."""
        if origin not in ("lidar", "ego"):
            raise ValueError(f"origin must be 'ego' or 'lidar', got {origin!r}")
        pose = ego2global @ lidar2ego if origin == "lidar" else np.asarray(ego2global)
        rotation = Quaternion(matrix=pose)
        angle = quaternion_yaw(Quaternion(list(rotation.q))) / np.pi * 180
        if origin == "ego":
            angle -= 90.0
        return cls(float(pose[0, 3]), float(pose[1, 3]), float(angle))

    @classmethod
    def of_frame(cls, frame: Frame) -> PatchPose:
        """The patch of a GT frame (same rectangle; the floats of the poses' own quaternions
        need `from_records` / `from_matrices`)."""
        return cls(frame.center_xy[0], frame.center_xy[1], math.degrees(frame.heading) - 90.0)

    def polygon(self, roi: Roi) -> shapely.Polygon:
        """The patch in global coordinates, as `get_patch_coord` builds it (box, then rotate)."""
        x_lo, y_lo, x_hi, y_hi = local_box(roi, 0.0)
        patch = shapely.box(self.x + x_lo, self.y + y_lo, self.x + x_hi, self.y + y_hi)
        return affinity.rotate(patch, self.angle, origin=(self.x, self.y), use_radians=False)

    def to_patch_matrices(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """`affinity.rotate(−angle, origin=centre)`'s and the translation's 6 coefficients."""
        angle = -self.angle * math.pi / 180.0
        cosp, sinp = math.cos(angle), math.sin(angle)
        cosp = 0.0 if abs(cosp) < 2.5e-16 else cosp
        sinp = 0.0 if abs(sinp) < 2.5e-16 else sinp
        x0, y0 = self.x, self.y
        rotate = (cosp, -sinp, sinp, cosp, x0 - x0 * cosp + y0 * sinp, y0 - x0 * sinp - y0 * cosp)
        return rotate, (1.0, 0.0, 0.0, 1.0, -x0, -y0)


def _matrix(record: dict) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = Quaternion(record["rotation"]).rotation_matrix
    matrix[:3, 3] = record["translation"]
    return matrix


def local_box(roi: Roi, margin: float) -> tuple[float, float, float, float]:
    """The ROI in the patch frame (x = −y_left, y = x_fwd), grown by `margin` (< 0 shrinks).

    For the baseline's centred ROI these are its own floats (−15 − 0.2, ...).
    """
    x_min, y_min, x_max, y_max = roi
    return (-y_max - margin, x_min - margin, -y_min + margin, x_max + margin)


def _affine(coords: np.ndarray, matrices: np.ndarray) -> np.ndarray:
    """`affine_transform`'s formula per vertex, each row with its own [a, b, d, e, xoff, yoff]."""
    a, b, d, e, xoff, yoff = matrices.T
    x, y = coords.T
    return np.stack([a * x + b * y + xoff, d * x + e * y + yoff], axis=1)


def to_patch_frames(
    geoms: np.ndarray, frame_of: np.ndarray, patches: Sequence[PatchPose]
) -> np.ndarray:
    """Move each geometry from global coordinates into its frame's patch frame."""
    coords, owner = shapely.get_coordinates(geoms, return_index=True)
    if not len(coords):
        return geoms.copy()
    steps = [patch.to_patch_matrices() for patch in patches]
    vertex_frame = frame_of[owner]
    for step in range(2):
        matrices = np.array([pair[step] for pair in steps], dtype=np.float64)
        coords = _affine(coords, matrices[vertex_frame])
    return shapely.set_coordinates(geoms.copy(), coords)


def clip_to_patches(
    polygons: np.ndarray,
    frame_of: np.ndarray,
    patches: Sequence[PatchPose],
    patch_polygons: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Records ∩ their frame's patch polygon, moved into the patch frame, a Polygon wrapped
    as a MultiPolygon. Returns the non-empty results and the index of the record of each.
    """
    clipped = shapely.intersection(polygons, patch_polygons[frame_of])
    kept = np.flatnonzero(~shapely.is_empty(clipped))
    moved = to_patch_frames(clipped[kept], frame_of[kept], patches)
    single = shapely.get_type_id(moved) == POLYGON
    moved[single] = shapely.multipolygons(moved[single], indices=np.arange(int(single.sum())))
    return moved, kept


def union_per_row(geoms: np.ndarray, row_of: np.ndarray, rows: int) -> np.ndarray:
    """`union_all` of each row's geometries (sorted by row), in order; empty rows give an empty
    collection, as `unary_union([])` does."""
    spans = groups(row_of, rows)
    width = max((s.stop - s.start for s in spans), default=0)
    table = np.full((rows, max(width, 1)), None, dtype=object)
    for row, span in enumerate(spans):
        table[row, : span.stop - span.start] = geoms[span]
    return shapely.union_all(table, axis=1)


def outline_lines(unions: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lines of the rings of each union (in the patch frame) cut by that union's box.

    Per union: all exteriors (clockwise) first, then all holes (counter-clockwise), the wrong
    orientation fixed by reversing the coordinates; each ring ∩ box, line-merged when
    multi-part, exploded. Returns the lines in order and the union index of each.
    """
    polygons, owner = shapely.get_parts(unions, return_index=True)
    is_polygon = shapely.get_type_id(polygons) == POLYGON
    polygons, owner = polygons[is_polygon], owner[is_polygon]
    rings, of_polygon = shapely.get_rings(polygons, return_index=True)
    hole = np.zeros(len(rings), dtype=bool)
    hole[1:] = of_polygon[1:] == of_polygon[:-1]
    order = np.lexsort((np.arange(len(rings)), hole, owner[of_polygon]))
    rings, hole, ring_owner = rings[order], hole[order], owner[of_polygon][order]
    flip = shapely.is_ccw(rings) != hole
    rings[flip] = shapely.reverse(rings[flip])
    cut = shapely.intersection(rings, boxes[ring_owner])
    multi = shapely.get_type_id(cut) == MULTILINESTRING
    cut[multi] = shapely.line_merge(cut[multi])
    lines, line_ring = line_parts(cut)
    return lines, ring_owner[line_ring]


def to_gt_frame(coords: np.ndarray) -> np.ndarray:
    """Patch-frame [K, 2] coordinates to the GT frame: (x_fwd, y_left) = (y, −x), exactly."""
    return np.stack([coords[:, 1], -coords[:, 0]], axis=1)


def sorted_hits(tree: shapely.STRtree, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frame, record) of every record truly intersecting a frame's patch, sorted."""
    frame_of_hit, hits = tree.query(patches, predicate="intersects")
    order = np.lexsort((hits, frame_of_hit))
    return frame_of_hit[order], hits[order]


class RingIndex:
    """The valid polygons of rules 2 and 3 (crossings, road segments, lanes, each in map-file
    order) in one STRtree; `lines_many` runs the chain for many samples at once."""

    CROSSING, ROAD, LANE = 0, 1, 2

    def __init__(
        self,
        crossings: Sequence[shapely.Polygon],
        roads: Sequence[shapely.Polygon],
        lanes: Sequence[shapely.Polygon],
    ) -> None:
        layers = (crossings, roads, lanes)
        self.polygons = np.asarray([p for layer in layers for p in layer], dtype=object)
        self.kind = np.repeat(np.arange(3), [len(layer) for layer in layers])
        self.tree = shapely.STRtree(self.polygons)

    def lines_many(
        self, patches: Sequence[PatchPose], roi: Roi
    ) -> list[list[tuple[MapClass, np.ndarray]]]:
        """Per sample: its crossing lines (rule 2), then its boundary lines (rule 3), [K, 2]
        in the GT frame, in the baseline's order."""
        count = len(patches)
        polygons = np.asarray([patch.polygon(roi) for patch in patches], dtype=object)
        frame_of_hit, hits = sorted_hits(self.tree, polygons)
        moved, kept = clip_to_patches(self.polygons[hits], frame_of_hit, patches, polygons)
        frame_of, kind = frame_of_hit[kept], self.kind[hits[kept]]
        # One union per (layer, frame) of its clipped records, in record order.
        row = kind * count + frame_of
        order = np.argsort(row, kind="stable")
        unions = union_per_row(moved[order], row[order], 3 * count).reshape(3, count)
        surfaces = shapely.union_all(unions[1:].T, axis=1)  # union([union(roads), union(lanes)])
        crossing_frames = np.unique(frame_of[kind == self.CROSSING])
        surface_frames = np.unique(frame_of[kind != self.CROSSING])
        grown = shapely.box(*local_box(roi, ROI_MARGIN))
        shrunk = shapely.box(*local_box(roi, -ROI_MARGIN))
        lines, owner = outline_lines(
            np.concatenate([unions[self.CROSSING, crossing_frames], surfaces[surface_frames]]),
            np.array([grown] * len(crossing_frames) + [shrunk] * len(surface_frames)),
        )
        frame_of_line = np.concatenate([crossing_frames, surface_frames])[owner]
        is_crossing = owner < len(crossing_frames)
        coords, line_of = shapely.get_coordinates(lines, return_index=True)
        coords = to_gt_frame(coords)
        result: list[list[tuple[MapClass, np.ndarray]]] = [[] for _ in patches]
        for i, span in enumerate(groups(line_of, len(lines))):
            class_id = MapClass.PED_CROSSING if is_crossing[i] else MapClass.BOUNDARY
            result[frame_of_line[i]].append((class_id, coords[span]))
        return result
