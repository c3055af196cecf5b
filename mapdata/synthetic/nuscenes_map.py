"""Map-expansion JSON (version 1.3 schema) of a synthetic road network, as the devkit reads it.

Every table `NuScenesMap` loads is written; layers the GT does not use (walkway, stop_line,
carpark_area, traffic_light, road_block) are present and empty, and so is lane_connector unless
lane connectors are asked for (`nuscenes_lanes`). Record order is the network's order, so tests
can reason about "file order".
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mapdata.synthetic.nuscenes_lanes import arcline_along, connectivity, lane_connectors
from mapdata.synthetic.nuscenes_roads import RoadNetwork

MAP_VERSION = "1.3"


class TokenSource:
    """Deterministic 32-hex-digit tokens from a seeded generator (nuScenes token format)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def __call__(self) -> str:
        return self._rng.bytes(16).hex()

    def many(self, count: int) -> list[str]:
        digits = self._rng.bytes(16 * count).hex()
        return [digits[32 * i : 32 * (i + 1)] for i in range(count)]


class _MapBuilder:
    """Accumulates node, line and polygon records and the layers that point at them."""

    def __init__(self, tokens: TokenSource) -> None:
        self.tokens = tokens
        self.layers: dict[str, list[dict[str, Any]]] = {
            name: []
            for name in (
                "polygon",
                "line",
                "node",
                "drivable_area",
                "road_segment",
                "road_block",
                "lane",
                "ped_crossing",
                "walkway",
                "stop_line",
                "carpark_area",
                "road_divider",
                "lane_divider",
                "traffic_light",
                "lane_connector",
            )
        }

    def nodes(self, coords: np.ndarray) -> list[str]:
        tokens = self.tokens.many(len(coords))
        self.layers["node"].extend(
            {"token": t, "x": float(x), "y": float(y)}
            for t, (x, y) in zip(tokens, coords.tolist(), strict=True)
        )
        return tokens

    def line(self, coords: np.ndarray) -> tuple[str, list[str]]:
        token, node_tokens = self.tokens(), self.nodes(coords)
        self.layers["line"].append({"token": token, "node_tokens": node_tokens})
        return token, node_tokens

    def polygon(self, exterior: np.ndarray, holes: list[np.ndarray] | None = None) -> str:
        token = self.tokens()
        self.layers["polygon"].append(
            {
                "token": token,
                "exterior_node_tokens": self.nodes(exterior),
                "holes": [{"node_tokens": self.nodes(hole)} for hole in holes or []],
            }
        )
        return token


def _divider_segments(node_tokens: list[str]) -> list[dict[str, str]]:
    return [{"node_token": t, "segment_type": "DOUBLE_DASHED_WHITE"} for t in node_tokens]


def _arcline(centerline: np.ndarray) -> list[dict[str, Any]]:
    """A single straight arcline path from the lane's first to its last centre point."""
    (x0, y0), (x1, y1) = centerline[0], centerline[-1]
    yaw = float(np.arctan2(y1 - y0, x1 - x0))
    length = float(np.hypot(x1 - x0, y1 - y0))
    return [
        {
            "start_pose": [float(x0), float(y0), yaw],
            "end_pose": [float(x1), float(y1), yaw],
            "shape": "LSR",
            "radius": 999.999,
            "segment_length": [0.0, length, 0.0],
        }
    ]


def build_map_json(
    net: RoadNetwork,
    tokens: TokenSource,
    drivable: list[tuple[np.ndarray, list[np.ndarray]]],
    extra_polygons: dict[str, list[np.ndarray]] | None = None,
    connector_tokens: TokenSource | None = None,
) -> dict[str, Any]:
    """The map-expansion document: tables of records in the devkit's v1.3 schema.

    `drivable` holds the drivable-area polygons (exterior, holes); `extra_polygons` appends
    raw exteriors to a layer ("ped_crossing", "lane", "road_segment"), e.g. invalid shapes for
    bad-input tests. With `connector_tokens`, lanes' arcline paths follow their centrelines and
    lane connectors (tokens, nodes and polygons from that source, appended after every other
    record) link them at the junctions; all other records stay as without.
    """
    builder = _MapBuilder(tokens)
    layers = builder.layers
    drivable_token = tokens()
    layers["drivable_area"].append(
        {"token": drivable_token, "polygon_tokens": [builder.polygon(e, h) for e, h in drivable]}
    )
    segment_tokens: list[str] = []
    for (exterior, holes), is_intersection in zip(
        net.road_segments, net.road_segment_is_intersection, strict=True
    ):
        segment_tokens.append(tokens())
        layers["road_segment"].append(
            {
                "token": segment_tokens[-1],
                "polygon_token": builder.polygon(exterior, holes),
                "is_intersection": is_intersection,
                "drivable_area_token": drivable_token,
            }
        )
    for divider in net.road_dividers:
        line_token, _ = builder.line(divider)
        layers["road_divider"].append(
            {"token": tokens(), "line_token": line_token, "road_segment_token": None}
        )
    divider_nodes: list[list[str]] = []
    for divider in net.lane_dividers:
        line_token, node_tokens = builder.line(divider)
        divider_nodes.append(node_tokens)
        layers["lane_divider"].append(
            {
                "token": tokens(),
                "line_token": line_token,
                "lane_divider_segments": _divider_segments(node_tokens),
            }
        )
    arclines: dict[str, list[dict[str, Any]]] = {}
    links: dict[str, dict[str, list[str]]] = {}
    lane_tokens: list[str] = []
    for exterior, centerline in zip(net.lanes, net.lane_centerlines, strict=True):
        token = tokens()
        lane_tokens.append(token)
        from_edge, _ = builder.line(exterior[[0, -1]])
        to_edge, _ = builder.line(exterior[[len(exterior) // 2 - 1, len(exterior) // 2]])
        layers["lane"].append(
            {
                "token": token,
                "polygon_token": builder.polygon(exterior),
                "lane_type": "CAR",
                "from_edge_line_token": from_edge,
                "to_edge_line_token": to_edge,
                "left_lane_divider_segments": [],
                "right_lane_divider_segments": [],
            }
        )
        arclines[token] = arcline_along(centerline) if connector_tokens else _arcline(centerline)
        links[token] = {"incoming": [], "outgoing": []}
    for exterior in net.ped_crossings:
        layers["ped_crossing"].append(
            {
                "token": tokens(),
                "polygon_token": builder.polygon(exterior),
                "road_segment_token": None,
            }
        )
    for layer, exteriors in (extra_polygons or {}).items():
        for exterior in exteriors:
            record: dict[str, Any] = {"token": tokens(), "polygon_token": builder.polygon(exterior)}
            if layer == "lane":
                record.update(
                    lane_type="CAR",
                    from_edge_line_token=None,
                    to_edge_line_token=None,
                    left_lane_divider_segments=[],
                    right_lane_divider_segments=[],
                )
            elif layer == "road_segment":
                record.update(is_intersection=False, drivable_area_token=drivable_token)
            else:
                record["road_segment_token"] = None
            layers[layer].append(record)
    if connector_tokens is not None:
        builder.tokens = connector_tokens
        connectors = lane_connectors(net)
        tokens_of_connectors = connector_tokens.many(len(connectors))
        for connector, token in zip(connectors, tokens_of_connectors, strict=True):
            layers["lane_connector"].append(
                {"token": token, "polygon_token": builder.polygon(connector.polygon)}
            )
            arclines[token] = arcline_along(connector.curve)
        links = connectivity(lane_tokens, connectors, tokens_of_connectors)
    return {
        "version": MAP_VERSION,
        "canvas_edge": [float(net.extent[0]), float(net.extent[1])],
        **layers,
        "arcline_path_3": arclines,
        "connectivity": links,
    }
