"""Literal reference of docs/gt_rules.md, nuScenes rules 2 and 3 as the baseline's chain runs them.

Written from docs/gt_rules.md (rule 2's chain of operations): per sample, the patch
built as the devkit's `get_patch_coord` builds it (centre and angle from lidar2global through
pyquaternion and `quaternion_yaw`, in degrees); per record, in file order, `is_valid`, polygon
∩ patch, `affinity.rotate` by −angle about the patch centre, `affinity.affine_transform`
translating the centre to the origin, a Polygon wrapped into a MultiPolygon; `unary_union`
(roads, lanes, then both); per polygon of the union its exterior, then (after all exteriors)
the holes, the coordinate list reversed where the orientation is wrong; ring ∩ the local box
grown (crossings) or shrunk (boundaries) by 0.2 m; `linemerge` of a MultiLineString; every
LineString part is an instance. All of it in the patch frame (x right, y forward); only the
result is relabelled to the GT frame, (x_fwd, y_left) = (y, −x).

It shares no code with mapdata on purpose; one deviation from the baseline: results the
baseline cannot take apart are skipped or taken apart instead of raising (a point left by a
ring ∩ box, an empty union, a union that is a GeometryCollection: GEOS gives one when a hole's
edge lies exactly on the patch border, polygon ∩ patch then holding a collapsed line; its
polygons are kept).
"""

from __future__ import annotations

import numpy as np
from nuscenes.eval.common.utils import quaternion_yaw
from nuscenes.map_expansion.map_api import NuScenesMap, NuScenesMapExplorer
from pyquaternion import Quaternion
from shapely import affinity, ops
from shapely.geometry import LinearRing, LineString, MultiLineString, MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry

PED_CROSSING, BOUNDARY = 1, 2
ROI_MARGIN = 0.2

PatchBox = tuple[float, float, float, float]


def pose_matrix(rotation: list[float], translation: list[float]) -> np.ndarray:
    """A record's 4x4 transform as the baseline builds it (pyquaternion's rotation matrix)."""
    matrix = np.eye(4)
    matrix[:3, :3] = Quaternion(rotation).rotation_matrix
    matrix[:3, 3] = translation
    return matrix


def baseline_patch(
    ego2global: np.ndarray,
    lidar2ego: np.ndarray,
    roi: tuple[float, float, float, float],
    origin: str = "lidar",
) -> tuple[PatchBox, float]:
    """(patch_box, patch_angle in degrees) of a sample, as the baseline's converter makes them.

    origin "ego" (not a baseline mode): the same construction on the ego pose, the angle being
    the ego's heading minus 90 degrees so the patch frame is again x right, y forward.
    """
    x_min, y_min, x_max, y_max = roi
    assert x_min == -x_max and y_min == -y_max, "the baseline's patch is centred"
    patch_h, patch_w = x_max - x_min, y_max - y_min
    pose = ego2global @ lidar2ego if origin == "lidar" else ego2global
    translation = list(pose[:3, 3])
    rotation = Quaternion(matrix=pose)
    angle = quaternion_yaw(Quaternion(list(rotation.q))) / np.pi * 180
    if origin != "lidar":
        angle -= 90.0
    return (translation[0], translation[1], patch_h, patch_w), angle


def _clipped(polygons: list[Polygon], patch_box: PatchBox, patch_angle: float) -> list:
    """The baseline's get_ped_crossing_line / get_contour_line over the given records."""
    patch_x, patch_y = patch_box[0], patch_box[1]
    patch = NuScenesMapExplorer.get_patch_coord(patch_box, patch_angle)
    result = []
    for polygon in polygons:
        if polygon.is_valid:
            new_polygon = polygon.intersection(patch)
            if not new_polygon.is_empty:
                new_polygon = affinity.rotate(
                    new_polygon, -patch_angle, origin=(patch_x, patch_y), use_radians=False
                )
                new_polygon = affinity.affine_transform(
                    new_polygon, [1.0, 0.0, 0.0, 1.0, -patch_x, -patch_y]
                )
                if new_polygon.geom_type == "Polygon":
                    new_polygon = MultiPolygon([new_polygon])
                result.append(new_polygon)
    return result


def _rings_to_lines(union: BaseGeometry, local_patch: Polygon) -> list[np.ndarray]:
    """The baseline's ring step: exteriors clockwise, then holes counter-clockwise; cut; merge."""
    if union.is_empty:
        return []
    if union.geom_type == "GeometryCollection":  # the deviation: its polygons
        union = MultiPolygon([part for part in union.geoms if isinstance(part, Polygon)])
    if union.geom_type != "MultiPolygon":
        union = MultiPolygon([union])
    exteriors = [poly.exterior for poly in union.geoms]
    interiors = [inter for poly in union.geoms for inter in poly.interiors]
    results = []
    for ext in exteriors:
        if ext.is_ccw:
            ext = LinearRing(list(ext.coords)[::-1])
        lines = ext.intersection(local_patch)
        if isinstance(lines, MultiLineString):
            lines = ops.linemerge(lines)
        results.append(lines)
    for inter in interiors:
        if not inter.is_ccw:
            inter = LinearRing(list(inter.coords)[::-1])
        lines = inter.intersection(local_patch)
        if isinstance(lines, MultiLineString):
            lines = ops.linemerge(lines)
        results.append(lines)
    instances: list[np.ndarray] = []
    for line in results:
        if line.is_empty:
            continue
        if line.geom_type == "MultiLineString":
            instances.extend(np.array(single.coords) for single in line.geoms)
        elif isinstance(line, LineString):
            instances.append(np.array(line.coords))
    return instances


def crossing_lines(
    crossings: list[Polygon], patch_box: PatchBox, patch_angle: float
) -> list[np.ndarray]:
    """Rule 2 in the patch frame (x right, y forward): ped_poly_geoms_to_instances."""
    union_segments = ops.unary_union(_clipped(crossings, patch_box, patch_angle))
    max_x, max_y = patch_box[3] / 2, patch_box[2] / 2
    local_patch = box(
        -max_x - ROI_MARGIN, -max_y - ROI_MARGIN, max_x + ROI_MARGIN, max_y + ROI_MARGIN
    )
    return _rings_to_lines(union_segments, local_patch)


def boundary_lines(
    roads: list[Polygon], lanes: list[Polygon], patch_box: PatchBox, patch_angle: float
) -> list[np.ndarray]:
    """Rule 3 in the patch frame (x right, y forward): poly_geoms_to_instances."""
    union_roads = ops.unary_union(_clipped(roads, patch_box, patch_angle))
    union_lanes = ops.unary_union(_clipped(lanes, patch_box, patch_angle))
    union_segments = ops.unary_union([union_roads, union_lanes])
    max_x, max_y = patch_box[3] / 2, patch_box[2] / 2
    local_patch = box(
        -max_x + ROI_MARGIN, -max_y + ROI_MARGIN, max_x - ROI_MARGIN, max_y - ROI_MARGIN
    )
    return _rings_to_lines(union_segments, local_patch)


def to_gt_frame(line: np.ndarray) -> np.ndarray:
    """Patch frame (x right, y forward) to the GT frame (x forward, y left), exactly."""
    return np.stack([line[:, 1], -line[:, 0]], axis=1)


def layer_polygons(nmap: NuScenesMap, layer: str) -> list[Polygon]:
    """Every record's polygon, in file order (records under 3 nodes, unbuildable, left out)."""
    polygons = []
    for record in getattr(nmap, layer):
        if len(nmap.get("polygon", record["polygon_token"])["exterior_node_tokens"]) >= 3:
            polygons.append(nmap.extract_polygon(record["polygon_token"]))
    return polygons


def reference_rings(
    nmap: NuScenesMap,
    ego2global: np.ndarray,
    lidar2ego: np.ndarray,
    roi: tuple[float, float, float, float] = (-30.0, -15.0, 30.0, 15.0),
    origin: str = "lidar",
) -> dict[int, list[np.ndarray]]:
    """Crossing and boundary lines [K, 2] in the GT frame, per class id, in the rules' order."""
    patch_box, patch_angle = baseline_patch(ego2global, lidar2ego, roi, origin)
    crossings = crossing_lines(layer_polygons(nmap, "ped_crossing"), patch_box, patch_angle)
    boundaries = boundary_lines(
        layer_polygons(nmap, "road_segment"), layer_polygons(nmap, "lane"), patch_box, patch_angle
    )
    return {
        PED_CROSSING: [to_gt_frame(line) for line in crossings],
        BOUNDARY: [to_gt_frame(line) for line in boundaries],
    }
