"""Checks of the map-expansion records the centerline rule reads: arcline paths, connectivity.

The devkit discretizes `arcline_path_3` and follows `connectivity` without checking them, so a
broken record surfaces as a ZeroDivisionError, a KeyError, a TypeError or NaN vertices far from
its cause. Each check here returns the problem of one record in words (None when it is sound),
for an InputError naming the map file and the record.
"""

from __future__ import annotations

import math
from typing import Any

ARCLINE_FIELDS = ("start_pose", "shape", "radius", "segment_length")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _finite_numbers(value: Any, count: int) -> bool:
    """A list of `count` finite numbers."""
    return (
        isinstance(value, list)
        and len(value) == count
        and all(_number(v) and math.isfinite(v) for v in value)
    )


def arcline_problem(paths: Any) -> str | None:
    """What is wrong with one record's `arcline_path_3` entry (a list of arcline paths)."""
    if not isinstance(paths, list):
        return f"arcline_path_3 entry is {type(paths).__name__}, not a list of arcline paths"
    for k, path in enumerate(paths):
        if not isinstance(path, dict):
            return f"arcline path {k} is {type(path).__name__}, not an object"
        missing = [field for field in ARCLINE_FIELDS if field not in path]
        if missing:
            return f"arcline path {k} lacks {', '.join(missing)}"
        if not _finite_numbers(path["start_pose"], 3):
            return f"arcline path {k}: start_pose {path['start_pose']!r} is not 3 finite numbers"
        if not isinstance(path["shape"], str):
            return f"arcline path {k}: shape {path['shape']!r} is not a string"
        radius = path["radius"]
        if not (_number(radius) and math.isfinite(radius) and radius > 0):
            return f"arcline path {k}: radius {radius!r} is not a finite positive number"
        lengths = path["segment_length"]
        if not (_finite_numbers(lengths, 3) and min(lengths) >= 0):
            return (
                f"arcline path {k}: segment_length {lengths!r} is not 3 finite non-negative numbers"
            )
    return None


def connectivity_problem(record: Any) -> str | None:
    """What is wrong with one record's `connectivity` entry ({incoming: [...], outgoing: [...]})."""
    if not isinstance(record, dict):
        return f"connectivity entry is {type(record).__name__}, not an object"
    for side in ("incoming", "outgoing"):
        if side not in record:
            return f"connectivity entry lacks {side}"
        tokens = record[side]
        if not (isinstance(tokens, list) and all(isinstance(t, str) for t in tokens)):
            return f"connectivity {side} {tokens!r} is not a list of tokens"
    return None
