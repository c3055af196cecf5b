"""Frames, patches, clipping and ring outlines of one frame: the core's per-frame geometry.

Used by the nuScenes converter, the viewer and the tests; the AV2 converter batches the same
rules over all frames of a log with `mapdata.geometry_batch`. Python loops only run over the
few polygons of a union result.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from mapdata.geometry_batch import Roi, cut_merge_explode


def yaw_from_rotation(rotation: np.ndarray) -> float:
    """Heading of a rotation matrix's x axis in the xy plane (radians, counter-clockwise)."""
    return math.atan2(float(rotation[1, 0]), float(rotation[0, 0]))


@dataclass(frozen=True)
class Frame:
    """A yaw-only 2D GT frame: origin `center_xy` in global coordinates, x axis along `heading`."""

    center_xy: tuple[float, float]
    heading: float

    @classmethod
    def from_pose(
        cls,
        global_from_ego: np.ndarray,
        origin: str = "ego",
        ego_from_lidar: np.ndarray | None = None,
    ) -> Frame:
        """The GT frame of a sample: the ego's, or the lidar's with x along the lidar's y axis.

        With origin="lidar" (nuScenes baseline parity) the frame sits at the lidar and its x axis
        is the lidar's y axis, so (x_fwd, y_left) = (y_lidar, -x_lidar).
        """
        if origin == "ego":
            pose = np.asarray(global_from_ego, dtype=np.float64)
            return cls((float(pose[0, 3]), float(pose[1, 3])), yaw_from_rotation(pose[:3, :3]))
        if origin != "lidar":
            raise ValueError(f"origin must be 'ego' or 'lidar', got {origin!r}")
        if ego_from_lidar is None:
            raise ValueError("origin='lidar' needs ego_from_lidar")
        global_from_lidar = np.asarray(global_from_ego, dtype=np.float64) @ np.asarray(
            ego_from_lidar, dtype=np.float64
        )
        heading = yaw_from_rotation(global_from_lidar[:3, :3]) + math.pi / 2.0
        return cls((float(global_from_lidar[0, 3]), float(global_from_lidar[1, 3])), heading)

    def patch(self, roi: Roi) -> shapely.Polygon:
        """The ROI rectangle of this frame, in global coordinates."""
        x_min, y_min, x_max, y_max = roi
        corners = np.array([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max]])
        return shapely.Polygon(self.to_global_xy(corners))

    def rotation(self) -> np.ndarray:
        """2×2 rotation taking frame axes to global axes."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        return np.array([[c, -s], [s, c]])

    def to_global_xy(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) @ self.rotation().T + np.asarray(self.center_xy)

    def to_frame_xy(self, points: np.ndarray) -> np.ndarray:
        """Global [K, 2] points to frame coordinates (rotation by -heading about the centre)."""
        shifted = np.asarray(points, dtype=np.float64)[:, :2] - np.asarray(self.center_xy)
        return shifted @ self.rotation()

    def to_frame(self, geoms: BaseGeometry | np.ndarray) -> BaseGeometry | np.ndarray:
        """Vectorized: move shapely geometries (2D) from global into this frame."""
        return shapely.transform(geoms, self.to_frame_xy)


def roi_box(roi: Roi, margin: float = 0.0) -> shapely.Polygon:
    """The ROI rectangle in the GT frame, grown by `margin` metres on every side (< 0 shrinks)."""
    x_min, y_min, x_max, y_max = roi
    return shapely.box(x_min - margin, y_min - margin, x_max + margin, y_max + margin)


def polygons_of(geom: BaseGeometry) -> list[shapely.Polygon]:
    """The non-empty polygons of a Polygon, MultiPolygon or collection, in order."""
    parts = shapely.get_parts(geom) if not geom.is_empty else []
    out: list[shapely.Polygon] = []
    for part in parts:
        if isinstance(part, shapely.Polygon):
            if not part.is_empty:
                out.append(part)
        elif isinstance(part, shapely.MultiPolygon | shapely.GeometryCollection):
            out.extend(polygons_of(part))
    return out


def line_parts(geoms: BaseGeometry | Iterable[BaseGeometry]) -> list[np.ndarray]:
    """Coordinates of every non-empty LineString part of the given geometries, in order.

    Points and polygons from degenerate intersections are dropped (they are not lines).
    """
    if isinstance(geoms, BaseGeometry):
        geoms = [geoms]
    out: list[np.ndarray] = []
    for geom in geoms:
        if geom is None or geom.is_empty:
            continue
        if isinstance(geom, shapely.LineString | shapely.LinearRing):
            coords = shapely.get_coordinates(geom, include_z=geom.has_z)
            if len(coords) >= 2:
                out.append(coords)
        elif isinstance(geom, shapely.MultiLineString | shapely.GeometryCollection):
            out.extend(line_parts(list(geom.geoms)))
    return out


def oriented_rings(polygon: shapely.Polygon, exterior_cw: bool) -> list[shapely.LineString]:
    """Exterior then holes as lines, exterior clockwise (or not) and holes the other way."""
    oriented = shapely.orient_polygons(polygon, exterior_cw=exterior_cw)
    rings = [oriented.exterior, *oriented.interiors]
    return [shapely.LineString(ring.coords) for ring in rings]


def polygon_outlines(
    geom: BaseGeometry, box: shapely.Polygon, exterior_cw: bool
) -> list[np.ndarray]:
    """Outline lines of every polygon of `geom` (docs/gt_rules.md ped-crossing / boundary rule).

    Each polygon's exterior is oriented clockwise (or counter-clockwise when exterior_cw is
    False) and its holes the other way; each ring is intersected with `box` and line-merged;
    every resulting line is returned, exteriors of all polygons first, then all holes, in order.
    """
    exteriors: list[shapely.LineString] = []
    holes: list[shapely.LineString] = []
    for polygon in polygons_of(geom):
        rings = oriented_rings(polygon, exterior_cw)
        exteriors.append(rings[0])
        holes.extend(rings[1:])
    return clip_and_merge([*exteriors, *holes], box)


def clip_and_merge(lines: Sequence[BaseGeometry], box: shapely.Polygon) -> list[np.ndarray]:
    """Intersect lines with a box, line-merge each multi-part result, explode into parts."""
    if not lines:
        return []
    parts, _ = cut_merge_explode(np.asarray(lines, dtype=object), box)
    return [shapely.get_coordinates(part, include_z=part.has_z) for part in parts]
