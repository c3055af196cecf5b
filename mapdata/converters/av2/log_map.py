"""Reading one AV2 log's vector map archive (`<log>/map/log_map_archive_*.json`) with the av2 API.

The only place that knows where the archive lives and what a broken one looks like: a missing
or second archive, malformed JSON, a missing field, non-finite coordinates or an empty
drivable-area list raise `InputError` naming the log and the file (and the record when one is at
fault). Records keep the order av2 returns them (the archive's order), which the GT rules rely on.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from av2.map.drivable_area import DrivableArea
from av2.map.lane_segment import LaneSegment
from av2.map.map_api import ArgoverseStaticMap
from av2.map.map_primitives import Point
from av2.map.pedestrian_crossing import PedestrianCrossing

from mapdata.errors import InputError

ARCHIVE_GLOB = "log_map_archive_*.json"
# `log_map_archive_<log_id>____<CITY>_city_<N>.json`: the city code follows the four underscores.
_CITY_PATTERN = re.compile(r"____([A-Z]+)_city_")
UNKNOWN_CITY = "unknown"


@dataclass(frozen=True)
class LogMap:
    """One log's vector map, records in archive order, with their geometry as float64 arrays.

    `lane_left[i]` / `lane_right[i]` are lane segment i's boundaries [K, 3]; `crossing_rings[i]`
    is crossing i's closed polygon (edge1 + reversed edge2, as av2's `polygon`);
    `area_rings[i]` is drivable area i's closed boundary (as av2's `xyz`).
    """

    log_id: str
    city: str
    path: Path
    lane_segments: list[LaneSegment]
    crossings: list[PedestrianCrossing]
    drivable_areas: list[DrivableArea]
    lane_left: list[np.ndarray]
    lane_right: list[np.ndarray]
    crossing_rings: list[np.ndarray]
    area_rings: list[np.ndarray]


def _xyz(points: list[Point]) -> np.ndarray:
    """[K, 3] float64 of av2 points: the values of av2's `.xyz`, without its per-point arrays."""
    return np.array([(p.x, p.y, p.z) for p in points], dtype=np.float64).reshape(-1, 3)


def _crossing_ring(crossing: PedestrianCrossing) -> np.ndarray:
    v0, v1 = _xyz(crossing.edge1.waypoints)
    v2, v3 = _xyz(crossing.edge2.waypoints)
    return np.array([v0, v1, v3, v2, v0])


def find_map_archive(log_dir: Path) -> Path:
    """The log's single map archive; an InputError when there is none or more than one."""
    map_dir = log_dir / "map"
    archives = sorted(map_dir.glob(ARCHIVE_GLOB)) if map_dir.is_dir() else []
    if not archives:
        raise InputError(map_dir, log_dir.name, f"no map archive ({ARCHIVE_GLOB}) in the log")
    if len(archives) > 1:
        names = ", ".join(p.name for p in archives)
        problem = f"{len(archives)} map archives, expected 1: {names}"
        raise InputError(map_dir, log_dir.name, problem)
    return archives[0]


def city_of(archive: Path) -> str:
    """City code (e.g. PIT, MIA) from the archive's name; `unknown` when the name has none."""
    match = _CITY_PATTERN.search(archive.name)
    return match.group(1) if match else UNKNOWN_CITY


def load_log_map(log_dir: Path) -> LogMap:
    """Read and validate the map archive of the log folder `log_dir`."""
    archive = find_map_archive(log_dir)
    log_id = log_dir.name
    try:
        avm = ArgoverseStaticMap.from_json(archive)
    except json.JSONDecodeError as error:
        raise InputError(archive, log_id, f"malformed JSON: {error}") from error
    except KeyError as error:
        raise InputError(archive, log_id, f"missing field {error} in a map record") from error
    except (TypeError, ValueError, AttributeError, IndexError) as error:
        raise InputError(archive, log_id, f"unreadable map record: {error}") from error
    segments = avm.get_scenario_lane_segments()
    crossings = avm.get_scenario_ped_crossings()
    areas = avm.get_scenario_vector_drivable_areas()
    lane_left = [_xyz(s.left_lane_boundary.waypoints) for s in segments]
    lane_right = [_xyz(s.right_lane_boundary.waypoints) for s in segments]
    _validate(log_id, archive, segments, crossings, areas, lane_left, lane_right)
    return LogMap(
        log_id=log_id,
        city=city_of(archive),
        path=archive,
        lane_segments=segments,
        crossings=crossings,
        drivable_areas=areas,
        lane_left=lane_left,
        lane_right=lane_right,
        crossing_rings=[_crossing_ring(c) for c in crossings],
        area_rings=[_xyz(a.area_boundary) for a in areas],
    )


def _is_id(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_links(log_id: str, where: Path, segment: LaneSegment) -> None:
    """Predecessors and successors are lists of segment ids, neighbours an id or null."""
    for field in ("predecessors", "successors"):
        links = getattr(segment, field)
        if not (isinstance(links, list) and all(_is_id(other) for other in links)):
            record = f"{log_id} lane_segment {segment.id} {field}"
            raise InputError(where, record, f"{links!r} is not a list of lane segment ids")
    for field in ("left_neighbor_id", "right_neighbor_id"):
        neighbor = getattr(segment, field)
        if neighbor is not None and not _is_id(neighbor):
            record = f"{log_id} lane_segment {segment.id} {field}"
            raise InputError(where, record, f"{neighbor!r} is not a lane segment id or null")


def _validate(
    log_id: str,
    where: Path,
    segments: list[LaneSegment],
    crossings: list[PedestrianCrossing],
    areas: list[DrivableArea],
    lane_left: list[np.ndarray],
    lane_right: list[np.ndarray],
) -> None:
    """Finite coordinates everywhere, enough vertices, lane links that are ids, at least one
    drivable area."""

    def check(xyz: np.ndarray, record: str, min_vertices: int) -> None:
        if len(xyz) < min_vertices:
            raise InputError(where, f"{log_id} {record}", f"needs >= {min_vertices} vertices")
        if not np.isfinite(xyz).all():
            raise InputError(where, f"{log_id} {record}", "non-finite (NaN/inf) coordinate")

    if not areas:
        raise InputError(where, log_id, "empty drivable_areas list (no road boundary)")
    for segment, left, right in zip(segments, lane_left, lane_right, strict=True):
        check(left, f"lane_segment {segment.id} left_lane_boundary", 2)
        check(right, f"lane_segment {segment.id} right_lane_boundary", 2)
        _check_links(log_id, where, segment)
    for crossing in crossings:
        check(_xyz(crossing.edge1.waypoints), f"pedestrian_crossing {crossing.id} edge1", 2)
        check(_xyz(crossing.edge2.waypoints), f"pedestrian_crossing {crossing.id} edge2", 2)
    for area in areas:
        # av2 repeats the first vertex, so a triangle has 4.
        check(_xyz(area.area_boundary), f"drivable_area {area.id} area_boundary", 4)
