"""The literal, slow reference of docs/gt_rules.md, "Argoverse 2 rules", to check the converter.

Written straight from the spec: per-record loops over the whole map, no spatial index, no
caching, networkx for the divider and centerline graphs, shapely calls one geometry at a time,
av2's own midpoint-line function for centerlines. It shares no code with `mapdata.converters`
beyond the map records it reads, so the two can disagree.
"""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import shapely
from av2.geometry.interpolate import NUM_CENTERLINE_INTERP_PTS, compute_midpoint_line
from av2.geometry.se3 import SE3
from shapely import affinity, ops
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry

from mapdata.converters.av2.log_map import LogMap

DIVIDER, PED_CROSSING, BOUNDARY, CENTERLINE = 0, 1, 2, 3


def patch_polygon(city_from_ego: np.ndarray, roi: tuple[float, float, float, float]) -> Polygon:
    """The ROI rectangle rotated by the ego's yaw and moved to its position, in city coords."""
    yaw = math.atan2(city_from_ego[1, 0], city_from_ego[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    x0, y0, x1, y1 = roi
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return Polygon(corners @ np.array([[c, -s], [s, c]]).T + city_from_ego[:2, 3])


def to_ego(coords: np.ndarray, ego_from_city: np.ndarray) -> np.ndarray:
    return coords @ ego_from_city[:3, :3].T + ego_from_city[:3, 3]


def polygon_to_ego(polygon: Polygon, ego_from_city: np.ndarray) -> Polygon:
    exterior = to_ego(np.array(polygon.exterior.coords), ego_from_city)
    holes = [to_ego(np.array(ring.coords), ego_from_city) for ring in polygon.interiors]
    return Polygon(exterior, holes)


def line_parts(geom: BaseGeometry) -> list[LineString]:
    """The non-empty LineString parts of a line-ish result, in order."""
    if geom.is_empty:
        return []
    if isinstance(geom, LineString):
        return [geom]
    parts: list[LineString] = []
    if hasattr(geom, "geoms"):
        for part in geom.geoms:
            parts.extend(line_parts(part))
    return parts


def clip_polygon_to_ego(
    polygon: Polygon, patch: Polygon, ego_from_city: np.ndarray
) -> MultiPolygon | None:
    """A valid map polygon clipped to the patch, moved to the ego frame; None if nothing's left."""
    if not polygon.is_valid:
        return None
    clipped = polygon.intersection(patch)
    if clipped.is_empty:
        return None
    pieces = clipped.geoms if hasattr(clipped, "geoms") else [clipped]
    moved = []
    for piece in pieces:
        if not isinstance(piece, Polygon) or piece.is_empty:
            continue
        ego_piece = polygon_to_ego(piece, ego_from_city)
        if ego_piece.is_valid:
            moved.append(ego_piece)
    return MultiPolygon(moved) if moved else None


def oriented(coords: np.ndarray, clockwise: bool) -> np.ndarray:
    """The ring's coordinates turned clockwise (or counter-clockwise)."""
    return coords[::-1] if shapely.LinearRing(coords).is_ccw == clockwise else coords


# ----------------------------------------------------------------------------- dividers
def reference_paths(side: dict[int, dict]) -> list[LineString]:
    graph = nx.DiGraph()
    for value in side.values():
        pts = np.round(value["polyline"], 3)
        for i in range(len(pts) - 1):
            graph.add_edge(tuple(pts[i]), tuple(pts[i + 1]))
        for pred in value["predecessors"]:
            if pred in side:
                graph.add_edge(tuple(np.round(side[pred]["polyline"], 3)[-1]), tuple(pts[0]))
        for succ in value["successors"]:
            if succ in side:
                graph.add_edge(tuple(pts[-1]), tuple(np.round(side[succ]["polyline"], 3)[0]))
    roots = [v for v, d in graph.in_degree() if d == 0]
    leaves = [v for v, d in graph.out_degree() if d == 0]
    paths = []
    for root in roots:
        for path in nx.all_simple_paths(graph, root, leaves):
            paths.append(LineString(path).simplify(0.2, preserve_topology=True))
    return paths


def reference_dividers(log_map: LogMap, patch: Polygon, ego_from_city: np.ndarray) -> list:
    nearby = []
    for ls in log_map.lane_segments:
        polygon = Polygon(ls.polygon_boundary)
        if polygon.is_valid and not polygon.intersection(patch).is_empty:
            nearby.append(ls)
    left: dict[int, dict] = {}
    right: dict[int, dict] = {}
    for ls in nearby:
        if ls.is_intersection:
            continue
        common = {"predecessors": ls.predecessors, "successors": ls.successors}
        if ls.left_neighbor_id is not None:
            left[ls.id] = {
                "polyline": ls.left_lane_boundary.xyz,
                "nb": ls.left_neighbor_id,
                **common,
            }
        if ls.right_neighbor_id is not None:
            right[ls.id] = {
                "polyline": ls.right_lane_boundary.xyz,
                "nb": ls.right_neighbor_id,
                **common,
            }
    for value in list(left.values()):
        if value["nb"] in right:
            del right[value["nb"]]
    for value in list(right.values()):
        if value["nb"] in left:
            del left[value["nb"]]
    return [(DIVIDER, line) for line in clip_move_dedup(
        reference_paths(left) + reference_paths(right), patch, ego_from_city)]  # fmt: skip


def clip_move_dedup(paths: list[LineString], patch: Polygon, ego_from_city: np.ndarray) -> list:
    """Each path clipped to the patch (parts are lines), moved to the ego frame; then a later
    line whose 1 m flat/mitre buffer has IoU >= 0.9 with a kept one is dropped."""
    lines = []
    for path in paths:
        for part in line_parts(path.intersection(patch)):
            lines.append(LineString(to_ego(np.array(part.coords), ego_from_city)))
    buffers = [line.buffer(1.0, cap_style="flat", join_style="mitre") for line in lines]
    removed = [False] * len(lines)
    kept = []
    for i in range(len(lines)):
        if removed[i]:
            continue
        kept.append(np.array(lines[i].coords))
        for j in range(i + 1, len(lines)):
            if removed[j]:
                continue
            union = buffers[i].union(buffers[j]).area
            iou = buffers[i].intersection(buffers[j]).area / union if union > 0 else 0.0
            if iou >= 0.9:
                removed[j] = True
    return kept


# ----------------------------------------------------------------------------- centerlines
def reference_centerlines(log_map: LogMap, patch: Polygon, ego_from_city: np.ndarray) -> list:
    """Rule 4: every lane segment (intersections too) whose valid polygon meets the patch, in
    map order; av2's midpoint centerline rounded to 1 mm; chained; clipped, moved, de-duplicated."""
    chosen: dict[int, dict] = {}
    for ls in log_map.lane_segments:
        polygon = Polygon(ls.polygon_boundary)
        if polygon.is_valid and not polygon.intersection(patch).is_empty:
            centerline, _ = compute_midpoint_line(
                ls.left_lane_boundary.xyz, ls.right_lane_boundary.xyz, NUM_CENTERLINE_INTERP_PTS
            )  # the body of av2's ArgoverseStaticMap.get_lane_segment_centerline
            chosen[ls.id] = {
                "polyline": centerline.round(3),
                "predecessors": ls.predecessors,
                "successors": ls.successors,
            }
    paths = reference_paths(chosen)
    return [(CENTERLINE, line) for line in clip_move_dedup(paths, patch, ego_from_city)]


# ----------------------------------------------------------------------------- crossings
def long_axis(geom: BaseGeometry) -> np.ndarray:
    """Longer of the first two edges of the min-area rectangle over convex-hull edge directions."""
    hull = geom.convex_hull
    coords = np.array(hull.exterior.coords)[:, :2]
    best = None
    for (x1, y1), (x2, y2) in itertools.pairwise(coords):
        length = math.sqrt((x2 - x1) ** 2 + (y2 - y1) ** 2)
        ux, uy = (x2 - x1) / length, (y2 - y1) / length
        vx, vy = -uy, ux
        rect = affinity.affine_transform(hull, (ux, uy, vx, vy, 0, 0)).envelope
        if best is None or rect.area < best[0].area:
            best = (rect, (ux, vx, uy, vy, 0, 0))
    assert best is not None
    rect = affinity.affine_transform(best[0], best[1])
    corners = np.array(rect.exterior.coords)[:3, :2]
    edges = corners[1:] - corners[:-1]
    lengths = np.linalg.norm(edges, axis=1)
    return edges[int(np.argmax(lengths))]


def bbox_intersects(a: BaseGeometry, b: BaseGeometry) -> bool:
    ax0, ay0, ax1, ay1 = a.bounds
    bx0, by0, bx1, by1 = b.bounds
    return not (ax1 < bx0 or bx1 < ax0 or ay1 < by0 or by1 < ay0)


def merged_parts(geom: BaseGeometry) -> list[LineString]:
    """Line parts of a ring cut by the box; a MultiLineString is line-merged first."""
    if isinstance(geom, MultiLineString):
        geom = ops.linemerge(geom)
    return line_parts(geom)


def concat_outline(geom: BaseGeometry) -> np.ndarray | None:
    parts = merged_parts(geom)
    if not parts:
        return None
    return np.concatenate([np.array(p.coords) for p in parts], axis=0)


def reference_crossings(
    log_map: LogMap, patch: Polygon, ego_from_city: np.ndarray, inner_box: Polygon
) -> list:
    polys = []
    for pc in log_map.crossings:
        clipped = clip_polygon_to_ego(Polygon(pc.polygon), patch, ego_from_city)
        if clipped is not None:
            polys.append(clipped)
    axes = [long_axis(p) for p in polys]
    absorbed = [False] * len(polys)
    merged = []
    for i in range(len(polys)):
        if absorbed[i]:
            continue
        absorbed[i] = True
        result: BaseGeometry = polys[i]
        for j in range(i + 1, len(polys)):
            if absorbed[j] or not bbox_intersects(polys[i], polys[j]):
                continue
            cos = axes[i] @ axes[j] / (np.linalg.norm(axes[i]) * np.linalg.norm(axes[j]))
            if 1.0 - abs(cos) < 0.01:
                result = result.union(polys[j])
                absorbed[j] = True
        merged.append(result)
    out = []
    for geom in merged:
        for poly in geom.geoms if hasattr(geom, "geoms") else [geom]:
            ring = oriented(np.array(poly.exterior.coords), clockwise=False)
            line = concat_outline(LineString(ring).intersection(inner_box))
            if line is not None:
                out.append((PED_CROSSING, line))
    return out


# ----------------------------------------------------------------------------- boundaries
def reference_boundaries(
    log_map: LogMap, patch: Polygon, ego_from_city: np.ndarray, inner_box: Polygon
) -> list:
    pieces = []
    for da in log_map.drivable_areas:
        clipped = clip_polygon_to_ego(Polygon(da.xyz), patch, ego_from_city)
        if clipped is not None:
            pieces.append(clipped)
    if not pieces:
        return []
    union = ops.unary_union(pieces)
    exteriors, holes = [], []
    for poly in union.geoms if hasattr(union, "geoms") else [union]:
        exteriors.append(oriented(np.array(poly.exterior.coords), clockwise=True))
        holes += [oriented(np.array(r.coords), clockwise=False) for r in poly.interiors]
    out = []
    for ring in exteriors + holes:
        parts = merged_parts(LineString(ring).intersection(inner_box))
        out.extend((BOUNDARY, np.array(p.coords)) for p in parts)
    return out


def reference_frame(
    city_from_ego: np.ndarray, roi: tuple[float, float, float, float]
) -> tuple[Polygon, np.ndarray]:
    """The patch (city frame) and ego_from_city (av2's SE3.inverse) of one pose."""
    city_pose = SE3(rotation=city_from_ego[:3, :3], translation=city_from_ego[:3, 3])
    return patch_polygon(city_from_ego, roi), city_pose.inverse().transform_matrix


def reference_instances(
    log_map: LogMap,
    city_from_ego: np.ndarray,
    roi: tuple[float, float, float, float],
    centerlines: bool = False,
) -> list[tuple[int, np.ndarray]]:
    """(class id, [K, 3] ego-frame polyline) per instance: dividers, crossings, boundaries, and
    with `centerlines` the centerlines."""
    patch, ego_from_city = reference_frame(city_from_ego, roi)
    x0, y0, x1, y1 = roi
    inner_box = box(x0 + 0.2, y0 + 0.2, x1 - 0.2, y1 - 0.2)
    return (
        reference_dividers(log_map, patch, ego_from_city)
        + reference_crossings(log_map, patch, ego_from_city, inner_box)
        + reference_boundaries(log_map, patch, ego_from_city, inner_box)
        + (reference_centerlines(log_map, patch, ego_from_city) if centerlines else [])
    )
