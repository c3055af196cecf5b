"""Per-map index of the nuScenes records the GT rules use, and the rules applied per sample.

Each map's divider lines and ped-crossing, road-segment and lane polygons are extracted once
(in map-file record order) and validated once. Dividers, crossings and the chunked map-wide
outline of union(road segments, lanes) share one shapely STRtree. Per sample only what truly
intersects the patch is taken, re-sorted into order, moved, clipped, unioned (crossings) and
outlined with vectorized shapely 2 (docs/gt_rules.md, "nuScenes rules"). The optional centerline
class has its own per-map index (`centerline_index`), built only when asked for.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence
from enum import IntEnum

import numpy as np
import shapely
from nuscenes.map_expansion.map_api import NuScenesMap

from mapdata.converters.nuscenes.centerline_index import CenterlineIndex
from mapdata.errors import InputError
from mapdata.geometry import Frame, line_parts, polygon_outlines, roi_box
from mapdata.geometry_batch import POLYGON, ROI_MARGIN, Roi
from mapdata.types import MapClass, MapInstance

LOGGER = logging.getLogger(__name__)
DIVIDER_LAYERS = ("road_divider", "lane_divider")
CHUNK_SEGMENTS = 48  # segments per indexed piece of the map-wide boundary outline
SLIVER_AREA = 1e-6  # m²: a union ring enclosing less is a numerical sliver


class NodeTable:
    """Node coordinates of a map and the lookup from node token to row."""

    def __init__(self, nmap: NuScenesMap) -> None:
        self.path = nmap.json_fname
        self.row = {node["token"]: i for i, node in enumerate(nmap.node)}
        self.xy = np.array([(node["x"], node["y"]) for node in nmap.node], dtype=np.float64)
        self.xy = self.xy.reshape(-1, 2)
        bad = ~np.isfinite(self.xy).all(axis=1)
        if bad.any():
            token = nmap.node[int(np.flatnonzero(bad)[0])]["token"]
            raise InputError(self.path, f"node {token}", "non-finite (NaN/inf) coordinate")

    def rows(self, tokens: list[str], record: str) -> list[int]:
        try:
            return [self.row[token] for token in tokens]
        except KeyError as error:
            raise InputError(self.path, record, f"node {error} is not in the node table") from None


def _polygons(
    nmap: NuScenesMap, layer: str, nodes: NodeTable, skipped: Counter[str]
) -> list[shapely.Polygon]:
    """Valid polygons of a layer's records, in file order; others are counted in `skipped`.

    Hole-free polygons (nearly all) are built in one vectorized call.
    """
    records = getattr(nmap, layer)
    geoms = np.full(len(records), None, dtype=object)
    plain: list[int] = []
    plain_rows: list[list[int]] = []
    for i, record in enumerate(records):
        polygon = nmap.get("polygon", record["polygon_token"])
        exterior = nodes.rows(polygon["exterior_node_tokens"], record["token"])
        if len(exterior) < 3:
            skipped[f"{layer}: degenerate polygon (< 3 nodes)"] += 1
            continue
        holes = [h["node_tokens"] for h in polygon["holes"] if h["node_tokens"]]
        if holes:
            rings = [nodes.xy[nodes.rows(hole, record["token"])] for hole in holes]
            geoms[i] = shapely.Polygon(nodes.xy[exterior], rings)
        else:
            plain.append(i)
            plain_rows.append(exterior)
    if plain:
        ring_of_vertex = np.repeat(np.arange(len(plain)), [len(rows) for rows in plain_rows])
        rings = shapely.linearrings(nodes.xy[np.concatenate(plain_rows)], indices=ring_of_vertex)
        geoms[plain] = shapely.polygons(rings)
    built = geoms[[geom is not None for geom in geoms]]
    valid = shapely.is_valid(built)
    if not valid.all():
        skipped[f"{layer}: invalid polygon"] += int((~valid).sum())
    return list(built[valid])


def _dividers(nmap: NuScenesMap, nodes: NodeTable, skipped: Counter[str]) -> list[shapely.Geometry]:
    rows: list[list[int]] = []
    for layer in DIVIDER_LAYERS:
        for record in getattr(nmap, layer):
            line = nmap.get("line", record["line_token"])
            line_rows = nodes.rows(line["node_tokens"], record["token"])
            if len(line_rows) < 2:
                skipped[f"{layer}: degenerate line (< 2 nodes)"] += 1
                continue
            rows.append(line_rows)
    if not rows:
        return []
    line_of_vertex = np.repeat(np.arange(len(rows)), [len(r) for r in rows])
    return list(shapely.linestrings(nodes.xy[np.concatenate(rows)], indices=line_of_vertex))


def _boundary_chunks(
    surfaces: list[shapely.Polygon], skipped: Counter[str]
) -> tuple[list[shapely.LineString], list[int]]:
    """The outline of union(road segments, lanes) of the whole map, as short ordered chunks.

    Rings are oriented as the boundary rule wants (exteriors clockwise, holes
    counter-clockwise), exteriors of all polygons first, then all holes, and cut into chunks
    of CHUNK_SEGMENTS segments so a patch query returns only the nearby pieces. Returns the
    chunks in ring order and the ring index of each. Zero-area sliver rings, which GEOS can
    leave in a union of polygons sharing edges, are dropped and counted in `skipped`.
    """
    if not surfaces:
        return [], []
    union = shapely.union_all(np.asarray(surfaces, dtype=object))
    parts = shapely.get_parts(union)
    polygons = shapely.orient_polygons(
        parts[shapely.get_type_id(parts) == POLYGON], exterior_cw=True
    )
    rings = list(shapely.get_exterior_ring(polygons))
    rings += [
        shapely.get_interior_ring(polygon, i)
        for polygon in polygons
        for i in range(shapely.get_num_interior_rings(polygon))
    ]
    slivers = shapely.area(shapely.polygons(rings)) < SLIVER_AREA
    if slivers.any():
        skipped["boundary: zero-area sliver ring of the road/lane union"] += int(slivers.sum())
    chunks: list[shapely.LineString] = []
    ring_of_chunk: list[int] = []
    for ring_index, ring in enumerate(np.asarray(rings, dtype=object)[~slivers]):
        coords = shapely.get_coordinates(ring)
        for start in range(0, len(coords) - 1, CHUNK_SEGMENTS):
            chunks.append(shapely.LineString(coords[start : start + CHUNK_SEGMENTS + 1]))
            ring_of_chunk.append(ring_index)
    return chunks, ring_of_chunk


class Layer(IntEnum):
    """Which rule a record feeds; records of all layers share one STRtree."""

    DIVIDER = 0
    PED_CROSSING = 1
    BOUNDARY = 2  # chunks of the map-wide outline of union(road segments, lanes)


class MapIndex:
    """The GT-relevant records of one nuScenes map, indexed for per-sample patch queries.

    Dividers and crossings are stored in map-file order, boundary chunks in ring order, so
    sorted STRtree hits come in the rules' order.
    """

    def __init__(self, nmap: NuScenesMap, centerlines: bool = False) -> None:
        nodes = NodeTable(nmap)
        self.centerlines = CenterlineIndex(nmap) if centerlines else None
        self.skipped: Counter[str] = Counter()
        dividers = _dividers(nmap, nodes, self.skipped)
        crossings = _polygons(nmap, "ped_crossing", nodes, self.skipped)
        surfaces = _polygons(nmap, "road_segment", nodes, self.skipped)
        surfaces += _polygons(nmap, "lane", nodes, self.skipped)
        chunks, ring_of_chunk = _boundary_chunks(surfaces, self.skipped)
        by_layer = {Layer.DIVIDER: dividers, Layer.PED_CROSSING: crossings, Layer.BOUNDARY: chunks}
        self.geoms = np.asarray([g for layer in Layer for g in by_layer[layer]], dtype=object)
        self.layer = np.concatenate(
            [np.full(len(by_layer[layer]), layer, dtype=np.int8) for layer in Layer]
        )
        # Ring of each boundary chunk (-1 for other records).
        self.ring = np.concatenate(
            [np.full(len(dividers) + len(crossings), -1), np.asarray(ring_of_chunk, dtype=int)]
        )
        self.tree = shapely.STRtree(self.geoms)
        for reason, count in sorted(self.skipped.items()):
            LOGGER.warning("map %s: skipped %d records: %s", nmap.map_name, count, reason)

    def instances_many(
        self, frames: Sequence[Frame], roi: Roi, frame_names: Sequence[str] | None = None
    ) -> list[list[MapInstance]]:
        """GT instances of many samples (a scene), with one patch query and one clip per kind.

        Records truly intersecting each patch, in order, are moved into that sample's frame and
        clipped to the ROI rectangle (an axis-aligned rectangle clip, GEOS's fast path: the
        same set as intersecting with the rotated patch in global coordinates). With
        `frame_names` (the frames' sample ids, named in errors) the centerlines follow the
        other classes; the index must then have been built with `centerlines=True`.
        """
        if not frames:
            return []
        lanes: list[list[np.ndarray]] = [[] for _ in frames]
        if frame_names is not None:
            if self.centerlines is None:
                raise ValueError("this MapIndex was built without centerlines")
            lanes = self.centerlines.centerlines_many(frames, roi, frame_names)
        patches = np.asarray([frame.patch(roi) for frame in frames], dtype=object)
        frame_of_hit, hits = self.tree.query(patches, predicate="intersects")
        order = np.lexsort((hits, frame_of_hit))
        frame_of_hit, hits = frame_of_hit[order], hits[order]
        bounds = np.searchsorted(frame_of_hit, np.arange(len(frames) + 1))
        moved = np.empty(len(hits), dtype=object)
        for i, frame in enumerate(frames):
            moved[bounds[i] : bounds[i + 1]] = frame.to_frame(
                self.geoms[hits[bounds[i] : bounds[i + 1]]]
            )
        layer = self.layer[hits]
        records = layer != Layer.BOUNDARY
        clipped = np.empty(len(hits), dtype=object)
        clipped[records] = shapely.clip_by_rect(moved[records], *roi)
        # The rectangle clip may return invalid polygons in rare cases: redo those exactly.
        invalid = records & ~shapely.is_valid(clipped)
        if invalid.any():
            clipped[invalid] = shapely.intersection(moved[invalid], shapely.box(*roi))
        x_min, y_min, x_max, y_max = roi
        clipped[~records] = shapely.clip_by_rect(
            moved[~records],
            x_min + ROI_MARGIN,
            y_min + ROI_MARGIN,
            x_max - ROI_MARGIN,
            y_max - ROI_MARGIN,
        )
        return [
            self._sample_instances(
                clipped[bounds[i] : bounds[i + 1]],
                layer[bounds[i] : bounds[i + 1]],
                self.ring[hits[bounds[i] : bounds[i + 1]]],
                roi,
            )
            + [_instance(MapClass.CENTERLINE, coords) for coords in lanes[i]]
            for i in range(len(frames))
        ]

    @staticmethod
    def _sample_instances(
        clipped: np.ndarray, layer: np.ndarray, ring: np.ndarray, roi: Roi
    ) -> list[MapInstance]:
        result = [
            _instance(MapClass.DIVIDER, coords)
            for coords in line_parts(list(clipped[layer == Layer.DIVIDER]))
        ]
        crossings = clipped[layer == Layer.PED_CROSSING]
        if len(crossings):
            union = crossings[0] if len(crossings) == 1 else shapely.union_all(crossings)
            outlines = polygon_outlines(union, roi_box(roi, ROI_MARGIN), exterior_cw=True)
            result.extend(_instance(MapClass.PED_CROSSING, coords) for coords in outlines)
        chunks = layer == Layer.BOUNDARY
        if chunks.any():
            outlines = _merge_rings(clipped[chunks], ring[chunks])
            result.extend(_instance(MapClass.BOUNDARY, coords) for coords in outlines)
        return result


def _merge_rings(clipped: np.ndarray, ring: np.ndarray) -> list[np.ndarray]:
    """Boundary lines from the clipped map-wide outline chunks: merge per ring, explode.

    The outline of union(clipped polygons) inside the ROI shrunk by ROI_MARGIN is the map-wide
    outline inside it (the patch's own edges lie outside the shrunk box), so the oriented
    map-wide rings clipped to it are the rule's lines; a ring's pieces are line-merged
    (directed, keeping the orientation), as the rule merges each ring's clipped parts.
    """
    result: list[np.ndarray] = []
    starts = np.flatnonzero(np.r_[True, ring[1:] != ring[:-1]])
    for begin, end in zip(starts, [*starts[1:], len(ring)], strict=True):
        pieces = line_parts(list(clipped[begin:end]))
        if len(pieces) > 1:
            merged = shapely.line_merge(shapely.MultiLineString(pieces), directed=True)
            pieces = line_parts(merged)
        result.extend(pieces)
    return result


def _instance(class_id: MapClass, coords: np.ndarray) -> MapInstance:
    polyline = coords[:, :2]
    first, last = polyline[0], polyline[-1]
    return MapInstance(class_id, polyline, closed=bool(first[0] == last[0] and first[1] == last[1]))
