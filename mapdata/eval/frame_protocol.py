"""Which frames of a GT cache are scored by default: its dataset profile's protocol.

`evaluate_map` and `train_mapgr`'s validation share this default (AV2: every 4th frame of the
split sorted by timestamp, MapTRv2's protocol; nuScenes: every key frame), so the two tools
score the same frames of a cache unless `--interval` / `--val-interval` says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mapdata.cache.manifest import Manifest
from mapdata.converters.registry import find_profile


@dataclass(frozen=True)
class FrameSelection:
    """The interval scored and the line that says why (printed at start)."""

    interval: int
    line: str


def protocol_interval(dataset: str) -> int:
    """The profile's `eval_interval` of `dataset`; 1 (every frame) for a dataset without one."""
    profile = find_profile(dataset)
    return 1 if profile is None else profile.eval_interval


def frame_selection(cache_dir: str | Path, interval: int | None) -> FrameSelection:
    """`interval` when given, else the cache's dataset protocol; InputError for a bad cache."""
    dataset = Manifest.load(Path(cache_dir) / "manifest.json").dataset
    profile = find_profile(dataset)
    chosen = interval if interval is not None else protocol_interval(dataset)
    if profile is not None:
        return FrameSelection(chosen, profile.protocol_line(chosen))
    which = "every frame" if chosen == 1 else f"one frame in {chosen}"
    return FrameSelection(chosen, f"scoring {which} (dataset {dataset!r} has no profile)")
