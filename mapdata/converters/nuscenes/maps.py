"""The nuScenes map expansion: each location's JSON checked, loaded and indexed once per process."""

from __future__ import annotations

import json
import re
from pathlib import Path

from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.map_expansion.map_api import locations as DEVKIT_LOCATIONS

from mapdata.converters.nuscenes.map_index import MapIndex
from mapdata.errors import InputError

MIN_MAP_VERSION = (1, 3)
_VERSION_FIELD = re.compile(rb'"version"\s*:\s*"([^"]*)"')
_MAP_INDEXES: dict[tuple[str, str], MapIndex] = {}


def _check_map_json(path: Path, location: str) -> None:
    """The map-expansion JSON exists and declares version >= 1.3 (the devkit's rule).

    The version is read with a byte search, not a JSON parse: the devkit parses the file
    (often 100+ MB) right after, and a missing "version" means 1.0 to it, as here.
    """
    if location not in DEVKIT_LOCATIONS:
        raise InputError(
            path, location, f"unknown nuScenes location; the devkit knows {DEVKIT_LOCATIONS}"
        )
    if not path.is_file():
        raise InputError(path, location, "missing map-expansion JSON for this location")
    match = _VERSION_FIELD.search(path.read_bytes())
    version = match.group(1).decode(errors="replace") if match else "1.0"
    try:
        parsed = tuple(int(part) for part in version.split("."))
    except ValueError:
        raise InputError(path, location, f"unreadable map version {version!r}") from None
    if parsed < MIN_MAP_VERSION:
        raise InputError(path, location, f"map version {version} is below 1.3; get the v1.3 maps")


def _load_map(root: str, location: str) -> NuScenesMap:
    path = Path(root) / "maps" / "expansion" / f"{location}.json"
    _check_map_json(path, location)
    try:
        return NuScenesMap(dataroot=str(root), map_name=location)
    except json.JSONDecodeError as error:
        raise InputError(path, location, f"not valid JSON: {error}") from error
    except KeyError as error:
        raise InputError(
            path, location, f"map-expansion JSON lacks a table or a referenced record: {error}"
        ) from error


def load_map_index(root: str, location: str, centerlines: bool = False) -> MapIndex:
    """The process's index of one map, built on first use only (again, once, if centerlines
    are asked for and the first build had none)."""
    key = (str(root), location)
    if key not in _MAP_INDEXES or (centerlines and _MAP_INDEXES[key].centerlines is None):
        _MAP_INDEXES[key] = MapIndex(_load_map(root, location), centerlines)
    return _MAP_INDEXES[key]
