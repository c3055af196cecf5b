"""Literal reference of docs/gt_rules.md's nuScenes rules: loops over every record of each layer.

Written straight from docs/gt_rules.md ("Frame and region of interest", "nuScenes
rules"), the way the baseline does it: per sample, extract every record with the devkit, test
validity, clip it to the rotated patch, move it with shapely.affinity, then union and outline.
It shares no code with mapdata's core on purpose; the indexed converter is tested against it.

The one deviation from the baseline: records with too few nodes for a shape (a line under 2
nodes, a polygon under 3) are skipped like invalid polygons instead of crashing shapely; for the
centerlines (rule 4, networkx as the baseline), links naming a token without a connectivity
record are ignored instead of crashing the devkit.
"""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
from nuscenes.map_expansion.map_api import NuScenesMap
from shapely import affinity, ops
from shapely.geometry import LinearRing, LineString, MultiLineString, Polygon, box
from shapely.geometry.base import BaseGeometry

DIVIDER, PED_CROSSING, BOUNDARY, CENTERLINE = 0, 1, 2, 3
ROI_MARGIN = 0.2


def _yaw_of_axis(rotation: np.ndarray, axis: int) -> float:
    """Heading in the global xy plane of a body axis (0 = x, 1 = y) of a 3x3 rotation."""
    return math.atan2(rotation[1, axis], rotation[0, axis])


class ReferenceFrame:
    """The patch and the global -> GT-frame move, as docs/gt_rules.md defines them.

    origin "ego": centred on the ego, rotated by the ego's yaw. origin "lidar": the baseline's
    construction literally: a box in the lidar's yaw frame (x right, y forward) rotated by the
    lidar's yaw, then the lidar frame relabelled (x_fwd, y_left) = (y_lidar, -x_lidar).
    """

    def __init__(
        self,
        ego2global: np.ndarray,
        lidar2ego: np.ndarray,
        roi: tuple[float, float, float, float],
        origin: str,
    ) -> None:
        x_min, y_min, x_max, y_max = roi
        if origin == "lidar":
            pose = ego2global @ lidar2ego
            self.yaw = _yaw_of_axis(pose[:3, :3], 0)
            local_box = box(-y_max, x_min, -y_min, x_max)  # lidar x = -y_left, y = x_fwd
            self.relabel = True
        else:
            pose = ego2global
            self.yaw = _yaw_of_axis(pose[:3, :3], 0)
            local_box = box(x_min, y_min, x_max, y_max)
            self.relabel = False
        self.center = (float(pose[0, 3]), float(pose[1, 3]))
        rotated = affinity.rotate(local_box, self.yaw, origin=(0, 0), use_radians=True)
        self.patch = affinity.translate(rotated, self.center[0], self.center[1])

    def to_local(self, geom: BaseGeometry) -> BaseGeometry:
        moved = affinity.translate(geom, -self.center[0], -self.center[1])
        moved = affinity.rotate(moved, -self.yaw, origin=(0, 0), use_radians=True)
        if self.relabel:
            moved = affinity.affine_transform(moved, [0, 1, -1, 0, 0, 0])
        return moved


def _lines_of(geom: BaseGeometry) -> list[LineString]:
    """Non-empty LineString parts of any geometry, in order."""
    if geom.is_empty:
        return []
    if isinstance(geom, LineString):
        return [geom]
    if hasattr(geom, "geoms"):
        return [line for part in geom.geoms for line in _lines_of(part)]
    return []


def _polygons_of(geom: BaseGeometry) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if hasattr(geom, "geoms"):
        return [poly for part in geom.geoms for poly in _polygons_of(part)]
    return []


def _extract_polygon(nmap: NuScenesMap, record: dict) -> Polygon | None:
    polygon_record = nmap.get("polygon", record["polygon_token"])
    if len(polygon_record["exterior_node_tokens"]) < 3:
        return None
    return nmap.explorer.extract_polygon(record["polygon_token"])


def _clipped_local_polygons(nmap: NuScenesMap, layer: str, frame: ReferenceFrame) -> list[Polygon]:
    result: list[Polygon] = []
    for record in getattr(nmap, layer):
        polygon = _extract_polygon(nmap, record)
        if polygon is None or not polygon.is_valid:
            continue
        clipped = polygon.intersection(frame.patch)
        if clipped.is_empty:
            continue
        result.extend(_polygons_of(frame.to_local(clipped)))
    return result


def _outline(union: BaseGeometry, local_box: Polygon) -> list[np.ndarray]:
    """Exteriors clockwise, holes counter-clockwise; clip, line-merge, explode.

    As the baseline: the exteriors of all polygons first, then all holes; a ring's clipped
    result is line-merged when it is a MultiLineString.
    """
    exteriors: list[LinearRing] = []
    holes: list[LinearRing] = []
    for polygon in _polygons_of(union):
        ring = LinearRing(polygon.exterior.coords)
        exteriors.append(LinearRing(list(ring.coords)[::-1]) if ring.is_ccw else ring)
        for hole in polygon.interiors:
            ring = LinearRing(hole.coords)
            holes.append(ring if ring.is_ccw else LinearRing(list(ring.coords)[::-1]))
    instances: list[np.ndarray] = []
    for ring in exteriors + holes:
        clipped = ring.intersection(local_box)
        if isinstance(clipped, MultiLineString):
            clipped = ops.linemerge(clipped)
        instances.extend(np.asarray(piece.coords)[:, :2] for piece in _lines_of(clipped))
    return instances


def reference_instances(
    nmap: NuScenesMap,
    ego2global: np.ndarray,
    lidar2ego: np.ndarray,
    roi: tuple[float, float, float, float] = (-30.0, -15.0, 30.0, 15.0),
    origin: str = "lidar",
) -> dict[int, list[np.ndarray]]:
    """GT polylines [K, 2] in the GT frame per class id, in the rules' order."""
    frame = ReferenceFrame(ego2global, lidar2ego, roi, origin)
    x_min, y_min, x_max, y_max = roi
    result: dict[int, list[np.ndarray]] = {DIVIDER: [], PED_CROSSING: [], BOUNDARY: []}

    for layer in ("road_divider", "lane_divider"):
        for record in getattr(nmap, layer):
            if len(nmap.get("line", record["line_token"])["node_tokens"]) < 2:
                continue
            line = nmap.explorer.extract_line(record["line_token"])
            if line.is_empty:
                continue
            clipped = line.intersection(frame.patch)
            if clipped.is_empty:
                continue
            for part in _lines_of(frame.to_local(clipped)):
                result[DIVIDER].append(np.asarray(part.coords)[:, :2])

    crossings = _clipped_local_polygons(nmap, "ped_crossing", frame)
    if crossings:
        grown = box(x_min - ROI_MARGIN, y_min - ROI_MARGIN, x_max + ROI_MARGIN, y_max + ROI_MARGIN)
        result[PED_CROSSING] = _outline(ops.unary_union(crossings), grown)

    roads = _clipped_local_polygons(nmap, "road_segment", frame)
    lanes = _clipped_local_polygons(nmap, "lane", frame)
    if roads or lanes:
        union = ops.unary_union([ops.unary_union(roads), ops.unary_union(lanes)])
        shrunk = box(x_min + ROI_MARGIN, y_min + ROI_MARGIN, x_max - ROI_MARGIN, y_max - ROI_MARGIN)
        result[BOUNDARY] = _outline(union, shrunk)
    return result


def _centerline_records(nmap: NuScenesMap, frame: ReferenceFrame) -> dict[str, dict]:
    """Rule 4's kept records, in order: clipped local centerline and links per token."""
    kept: dict[str, dict] = {}
    for layer in ("lane_connector", "lane"):
        for record in getattr(nmap, layer):
            if record["polygon_token"] is None:
                continue
            polygon = _extract_polygon(nmap, record)
            if polygon is None or not polygon.is_valid:
                continue
            if polygon.intersection(frame.patch).is_empty:
                continue
            poses = nmap.discretize_lanes([record["token"]], 0.5)[record["token"]]
            if not poses:
                continue
            line = LineString(np.array(poses)[:, :2].round(3))
            clipped = line.intersection(frame.patch)
            if clipped.is_empty:
                continue
            parts = _lines_of(frame.to_local(clipped))
            if not parts:
                continue
            known = record["token"] in nmap.connectivity
            kept[record["token"]] = {
                "parts": parts,
                "incoming": nmap.get_incoming_lane_ids(record["token"]) if known else [],
                "outgoing": nmap.get_outgoing_lane_ids(record["token"]) if known else [],
            }
    return kept


def reference_centerlines(
    nmap: NuScenesMap,
    ego2global: np.ndarray,
    lidar2ego: np.ndarray,
    roi: tuple[float, float, float, float] = (-30.0, -15.0, 30.0, 15.0),
    origin: str = "lidar",
) -> list[np.ndarray]:
    """Rule 4's centerlines [K, 2] in the GT frame, in order (networkx, as the baseline)."""
    frame = ReferenceFrame(ego2global, lidar2ego, roi, origin)
    kept = _centerline_records(nmap, frame)
    graph = nx.DiGraph()

    def nodes(part: LineString) -> list[tuple[float, float]]:
        return [tuple(row) for row in np.asarray(part.coords)[:, :2].round(3).tolist()]

    for value in kept.values():
        for part in value["parts"]:
            points = nodes(part)
            for tail, head in itertools.pairwise(points):
                graph.add_edge(tail, head)
        start = nodes(value["parts"][0])[0]
        end = nodes(value["parts"][-1])[-1]
        for pred in value["incoming"]:
            if pred in kept:
                graph.add_edge(nodes(kept[pred]["parts"][-1])[-1], start)
        for succ in value["outgoing"]:
            if succ in kept:
                graph.add_edge(end, nodes(kept[succ]["parts"][0])[0])
    roots = [node for node, degree in graph.in_degree() if degree == 0]
    leaves = [node for node, degree in graph.out_degree() if degree == 0]
    result: list[np.ndarray] = []
    for root in roots:
        for path in nx.all_simple_paths(graph, root, leaves):
            line = LineString(path).simplify(0.2, preserve_topology=True)
            result.extend(np.asarray(part.coords)[:, :2] for part in _lines_of(line))
    return result
