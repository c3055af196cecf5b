"""Per-map index of the lane centerlines, and the centerline rule applied to a scene's frames.

docs/gt_rules.md, "nuScenes rules" 4. Per map: the `lane_connector`, `lane` records in file order,
their polygons (validated once, indexed in an STRtree), every lane's devkit discretization
(`discretize_lanes`, 0.5 m, 2D, rounded to 1 mm in global coordinates) and its incoming and
outgoing records (`get_incoming_lane_ids` / `get_outgoing_lane_ids`). Per scene: one patch
query, one move per frame and one rectangle clip over the hit lines, the chaining of
`centerline_chain` over all frames in one batch (each frame its own graph), and one batched
simplification (0.2 m, topology preserving).

Bad records are skipped and counted with their tokens named (one warning per map): a null or
degenerate or invalid polygon, no arcline path, no connectivity record, and links naming a
token that is no lane or lane connector of the map (the link is dropped, the record kept).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from nuscenes.map_expansion.map_api import NuScenesMap

from mapdata.converters.lane_graph import MAX_PATHS, PathLimitError
from mapdata.converters.nuscenes.centerline_chain import FrameLanes, centerline_paths
from mapdata.converters.nuscenes.lane_records import arcline_problem, connectivity_problem
from mapdata.errors import InputError
from mapdata.geometry import Frame
from mapdata.geometry_batch import Roi, groups, line_parts

LOGGER = logging.getLogger(__name__)
CENTERLINE_LAYERS = ("lane_connector", "lane")
RESOLUTION = 0.5  # m, the devkit's discretization step
SIMPLIFY_TOLERANCE = 0.2  # m
MONOTONE_MARGIN = 1e-9  # relative: far above float error, so "monotone" holds exactly
NAMED_PER_REASON = 5  # tokens quoted per skip reason in the warning


@dataclass(frozen=True)
class LinkTable:
    """Each row's linked rows in list order, flat: row r's are `rows[start[r]:start[r + 1]]`."""

    start: np.ndarray  # [M + 1] int
    rows: np.ndarray  # [L] int

    @classmethod
    def of(cls, linked: Sequence[Sequence[int]]) -> LinkTable:
        counts = [len(rows) for rows in linked]
        return cls(
            start=np.cumsum([0, *counts]),
            rows=np.fromiter(itertools.chain.from_iterable(linked), np.int64, sum(counts)),
        )


class CenterlineIndex:
    """The centerline records of one map: polygons in an STRtree, lines and links by row."""

    def __init__(self, nmap: NuScenesMap) -> None:
        self.path = nmap.json_fname
        self.skipped: dict[str, list[str]] = {}
        tokens, polygons = self._polygons(nmap)
        for token in tokens:
            problem = arcline_problem(nmap.arcline_path_3.get(token, []))
            if problem:
                raise InputError(self.path, f"arcline_path_3 {token}", problem)
        poses = nmap.discretize_lanes(tokens, RESOLUTION)
        self.tokens: list[str] = []
        lines: list[shapely.LineString] = []
        kept_polygons: list[shapely.Polygon] = []
        for token, polygon in zip(tokens, polygons, strict=True):
            if not len(poses[token]):
                self._skip("no arcline path", token)
                continue
            line = shapely.LineString(np.round(np.asarray(poses[token])[:, :2], 3))
            if line.length == 0:  # GEOS's line ∩ polygon is empty: the rule skips it
                self._skip("zero-length centerline (its points coincide at 1 mm)", token)
                continue
            self.tokens.append(token)
            lines.append(line)
            kept_polygons.append(polygon)
        self.lines = np.asarray(lines, dtype=object)
        # GEOS's line ∩ polygon splits a line where it meets itself (a 1 mm back-step after
        # the rounding, a crossing) and may start a closed one elsewhere: those lines are
        # clipped by GEOS's intersection itself, the others by the cheaper rectangle clip,
        # which gives the same parts for them.
        self.clip_literally = ~shapely.is_simple(self.lines) | shapely.is_closed(self.lines)
        self.polygons = np.asarray(kept_polygons, dtype=object)
        self.tree = shapely.STRtree(self.polygons)
        incoming, outgoing = self._links(nmap)
        self.incoming, self.outgoing = LinkTable.of(incoming), LinkTable.of(outgoing)
        for reason, named in self.skipped.items():
            shown = ", ".join(named[:NAMED_PER_REASON]) + (
                ", ..." if len(named) > NAMED_PER_REASON else ""
            )
            LOGGER.warning(
                "map %s: skipped %d centerline records: %s (%s)",
                nmap.map_name,
                len(named),
                reason,
                shown,
            )

    def _skip(self, reason: str, record: str) -> None:
        self.skipped.setdefault(reason, []).append(record)

    def _polygons(self, nmap: NuScenesMap) -> tuple[list[str], list[shapely.Polygon]]:
        """Tokens and valid polygons of the centerline layers' records, in rule order."""
        tokens: list[str] = []
        polygons: list[shapely.Polygon] = []
        xy = {node["token"]: (node["x"], node["y"]) for node in nmap.node}
        for layer in CENTERLINE_LAYERS:
            for record in getattr(nmap, layer):
                if record.get("polygon_token") is None:
                    self._skip(f"{layer}: null polygon_token", record["token"])
                    continue
                polygon = nmap.get("polygon", record["polygon_token"])
                try:
                    exterior = [xy[t] for t in polygon["exterior_node_tokens"]]
                    holes = [[xy[t] for t in h["node_tokens"]] for h in polygon["holes"]]
                except KeyError as error:
                    raise InputError(
                        self.path, record["token"], f"node {error} is not in the node table"
                    ) from None
                if len(exterior) < 3:
                    self._skip(f"{layer}: degenerate polygon (< 3 nodes)", record["token"])
                    continue
                tokens.append(record["token"])
                polygons.append(shapely.Polygon(exterior, [h for h in holes if h]))
        valid = shapely.is_valid(np.asarray(polygons, dtype=object)) if polygons else []
        for token, ok in zip(tokens, valid, strict=True):
            if not ok:
                self._skip("invalid polygon", token)
        return (
            [t for t, ok in zip(tokens, valid, strict=True) if ok],
            [p for p, ok in zip(polygons, valid, strict=True) if ok],
        )

    def _links(self, nmap: NuScenesMap) -> tuple[list[list[int]], list[list[int]]]:
        """Rows of each row's incoming and outgoing records (those with a centerline)."""
        row = {token: i for i, token in enumerate(self.tokens)}
        known = {r["token"] for layer in CENTERLINE_LAYERS for r in getattr(nmap, layer)}
        incoming: list[list[int]] = []
        outgoing: list[list[int]] = []
        for token in self.tokens:
            if token not in nmap.connectivity:
                self._skip("no connectivity record (no links)", token)
                incoming.append([])
                outgoing.append([])
                continue
            problem = connectivity_problem(nmap.connectivity[token])
            if problem:
                raise InputError(self.path, f"connectivity {token}", problem)
            for side, getter in (
                (incoming, nmap.get_incoming_lane_ids),
                (outgoing, nmap.get_outgoing_lane_ids),
            ):
                rows: list[int] = []
                for other in getter(token):
                    if other in row:
                        rows.append(row[other])
                    elif other not in known:
                        self._skip(
                            "connectivity names an unknown token (link dropped)",
                            f"{token} -> {other}",
                        )
                side.append(rows)
        return incoming, outgoing

    def centerlines_many(
        self, frames: Sequence[Frame], roi: Roi, frame_names: Sequence[str]
    ) -> list[list[np.ndarray]]:
        """Centerline polylines [K, 2] of each frame, in the rule's path order."""
        if not frames or not len(self.lines):
            return [[] for _ in frames]
        patches = np.asarray([frame.patch(roi) for frame in frames], dtype=object)
        frame_of_hit, hits = self.tree.query(patches, predicate="intersects")
        order = np.lexsort((hits, frame_of_hit))
        frame_of_hit, hits = frame_of_hit[order], hits[order]
        spans = groups(frame_of_hit, len(frames))
        source = self.lines[hits]
        literal = self.clip_literally[hits]
        if literal.any():  # GEOS's line ∩ patch in global coordinates, as the rule says
            source[literal] = shapely.intersection(source[literal], patches[frame_of_hit[literal]])
        clipped = np.empty(len(hits), dtype=object)
        for frame, rows in zip(frames, spans, strict=True):
            clipped[rows] = frame.to_frame(source[rows])
        clipped[~literal] = shapely.clip_by_rect(clipped[~literal], *roi)
        parts, hit_of_part = line_parts(clipped)
        if not len(parts):
            return [[] for _ in frames]
        coords, part_of_vertex = shapely.get_coordinates(parts, return_index=True)
        # The kept records: hits with a clipped part, frame by frame in rule (row) order.
        kept_hits, record_of_part = np.unique(hit_of_part, return_inverse=True)
        frame_of_record = frame_of_hit[kept_hits]
        row_of_record = hits[kept_hits]
        record_key = frame_of_record * len(self.lines) + row_of_record  # ascending
        record, pred = self._kept_links(self.incoming, frame_of_record, row_of_record, record_key)
        source, succ = self._kept_links(self.outgoing, frame_of_record, row_of_record, record_key)
        lanes = FrameLanes(
            coords=coords,
            part_of=part_of_vertex,
            record_of_part=record_of_part,
            frame_of_record=frame_of_record,
            incoming=np.stack([pred, record], axis=1),
            outgoing=np.stack([source, succ], axis=1),
            frames=len(frames),
        )
        try:
            paths_per_frame = centerline_paths(lanes, MAX_PATHS)
        except PathLimitError as error:
            raise InputError(self.path, frame_names[error.frame], str(error)) from None
        simplified = _simplify([p for paths in paths_per_frame for p in paths])
        bounds = np.cumsum([0, *map(len, paths_per_frame)]).tolist()
        return [simplified[a:b] for a, b in itertools.pairwise(bounds)]

    def _kept_links(
        self,
        links: LinkTable,
        frame_of_record: np.ndarray,
        row_of_record: np.ndarray,
        record_key: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Each kept record's links (in list order) to records kept in the same frame, as
        (record, other record) positions among the kept records."""
        first = links.start[row_of_record]
        counts = links.start[row_of_record + 1] - first
        owner = np.repeat(np.arange(len(row_of_record)), counts)
        offsets = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
        other_key = frame_of_record[owner] * len(self.lines) + links.rows[first[owner] + offsets]
        found = np.minimum(np.searchsorted(record_key, other_key), len(record_key) - 1)
        kept = record_key[found] == other_key
        return owner[kept], found[kept]


def _simplify(paths: list[np.ndarray]) -> list[np.ndarray]:
    """Each path as a line simplified with 0.2 m tolerance (topology preserving), batched.

    GEOS's topology-preserving simplifier runs Douglas-Peucker's recursion and only deviates
    from it where a flattened segment would cross another part of the line. A path strictly
    monotone along its chord (every segment's projection on end - start positive) cannot
    cross itself that way: the segments of disjoint sections project on disjoint intervals.
    Those paths (nearly all lanes) take the plain Douglas-Peucker call, 20x cheaper, with the
    same result; the others the topology-preserving one.
    """
    if not paths:
        return []
    lengths = np.array([len(p) for p in paths])
    path_of_vertex = np.repeat(np.arange(len(paths)), lengths)
    coords = np.concatenate(paths)
    lines = shapely.linestrings(coords, indices=path_of_vertex)
    ends = np.cumsum(lengths)
    chord = coords[ends - 1] - coords[ends - lengths]
    inner = np.flatnonzero(path_of_vertex[1:] == path_of_vertex[:-1])
    steps = coords[inner + 1] - coords[inner]
    owner = path_of_vertex[inner]
    along = np.einsum("ij,ij->i", steps, chord[owner])
    margin = MONOTONE_MARGIN * np.linalg.norm(steps, axis=1) * np.linalg.norm(chord[owner], axis=1)
    crossing = np.zeros(len(paths), bool)
    crossing[owner[along <= margin]] = True
    simple = np.empty(len(paths), dtype=object)
    simple[~crossing] = shapely.simplify(
        lines[~crossing], SIMPLIFY_TOLERANCE, preserve_topology=False
    )
    simple[crossing] = shapely.simplify(lines[crossing], SIMPLIFY_TOLERANCE, preserve_topology=True)
    out, line_of = shapely.get_coordinates(simple, return_index=True)
    return [out[rows] for rows in groups(line_of, len(paths))]
