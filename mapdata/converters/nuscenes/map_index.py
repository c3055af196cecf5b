"""Per-map index of the nuScenes records the GT rules use, and the rules applied per sample.

Each map's divider lines and ped-crossing, road-segment and lane polygons are extracted once
(in map-file record order) and validated once, dividers into one shapely STRtree, polygons into
another. Per scene only what truly intersects each sample's patch is taken, in record order:
dividers are moved and clipped in the GT frame; crossings and boundaries go through the baseline's
chain in its patch frame (`rings`), so their vertex sequences are the baseline's (docs/gt_rules.md,
"nuScenes rules"). All of it with vectorized shapely 2 calls over the scene's samples. The optional
centerline class has its own per-map index (`centerline_index`), built only when asked for.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence

import numpy as np
import shapely
from nuscenes.map_expansion.map_api import NuScenesMap

from mapdata.converters.nuscenes.centerline_index import CenterlineIndex
from mapdata.converters.nuscenes.rings import PatchPose, RingIndex, sorted_hits
from mapdata.errors import InputError
from mapdata.geometry import Frame, line_parts
from mapdata.geometry_batch import Roi
from mapdata.types import MapClass, MapInstance

LOGGER = logging.getLogger(__name__)
DIVIDER_LAYERS = ("road_divider", "lane_divider")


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


class MapIndex:
    """The GT-relevant records of one nuScenes map, indexed for per-sample patch queries.

    Dividers in one STRtree (in map-file order, so sorted hits come in the rule's order), the
    polygon layers of rules 2 and 3 in a `RingIndex`.
    """

    def __init__(self, nmap: NuScenesMap, centerlines: bool = False) -> None:
        nodes = NodeTable(nmap)
        self.centerlines = CenterlineIndex(nmap) if centerlines else None
        self.skipped: Counter[str] = Counter()
        self.dividers = np.asarray(_dividers(nmap, nodes, self.skipped), dtype=object)
        self.divider_tree = shapely.STRtree(self.dividers)
        self.rings = RingIndex(
            _polygons(nmap, "ped_crossing", nodes, self.skipped),
            _polygons(nmap, "road_segment", nodes, self.skipped),
            _polygons(nmap, "lane", nodes, self.skipped),
        )
        for reason, count in sorted(self.skipped.items()):
            LOGGER.warning("map %s: skipped %d records: %s", nmap.map_name, count, reason)

    def instances_many(
        self,
        frames: Sequence[Frame],
        roi: Roi,
        frame_names: Sequence[str] | None = None,
        patches: Sequence[PatchPose] | None = None,
    ) -> list[list[MapInstance]]:
        """GT instances of many samples (a scene), each rule batched over all of them.

        Dividers: records truly intersecting each frame's patch, in order, moved into the frame
        and clipped to the ROI rectangle (an axis-aligned rectangle clip, GEOS's fast path: the
        same set as intersecting with the rotated patch in global coordinates). Crossings and
        boundaries: the baseline's chain in each sample's `patches` entry (`rings`; default
        `PatchPose.of_frame`, the same rectangle up to rounding). With `frame_names` (the
        frames' sample ids, named in errors) the centerlines follow the other classes; the
        index must then have been built with `centerlines=True`.
        """
        if not frames:
            return []
        lanes: list[list[np.ndarray]] = [[] for _ in frames]
        if frame_names is not None:
            if self.centerlines is None:
                raise ValueError("this MapIndex was built without centerlines")
            lanes = self.centerlines.centerlines_many(frames, roi, frame_names)
        if patches is None:
            patches = [PatchPose.of_frame(frame) for frame in frames]
        dividers = self._dividers_many(frames, roi)
        rings = self.rings.lines_many(patches, roi)
        return [
            [_instance(MapClass.DIVIDER, coords) for coords in dividers[i]]
            + [_instance(class_id, coords) for class_id, coords in rings[i]]
            + [_instance(MapClass.CENTERLINE, coords) for coords in lanes[i]]
            for i in range(len(frames))
        ]

    def _dividers_many(self, frames: Sequence[Frame], roi: Roi) -> list[list[np.ndarray]]:
        patches = np.asarray([frame.patch(roi) for frame in frames], dtype=object)
        frame_of_hit, hits = sorted_hits(self.divider_tree, patches)
        bounds = np.searchsorted(frame_of_hit, np.arange(len(frames) + 1))
        moved = np.empty(len(hits), dtype=object)
        for i, frame in enumerate(frames):
            moved[bounds[i] : bounds[i + 1]] = frame.to_frame(
                self.dividers[hits[bounds[i] : bounds[i + 1]]]
            )
        clipped = shapely.clip_by_rect(moved, *roi)
        # The rectangle clip may return invalid geometries in rare cases: redo those exactly.
        invalid = ~shapely.is_valid(clipped)
        if invalid.any():
            clipped[invalid] = shapely.intersection(moved[invalid], shapely.box(*roi))
        return [line_parts(list(clipped[bounds[i] : bounds[i + 1]])) for i in range(len(frames))]


def _instance(class_id: MapClass, coords: np.ndarray) -> MapInstance:
    polyline = coords[:, :2]
    first, last = polyline[0], polyline[-1]
    return MapInstance(class_id, polyline, closed=bool(first[0] == last[0] and first[1] == last[1]))
