"""MapTracker's GT track file (`*_gt_tracks.pkl`) from the cache's track ids, for an export.

woodfrog/maptracker `tools/tracking/prepare_gt_tracks.py` writes `{scene: {"sample_ids":
[dataset index of each frame, in time order], "instance_ids": [per frame {label: {local_idx:
global_id}}]}}`: `local_idx` the instance's position in its label's list of that frame's
annotation, `global_id` counted from 0 per scene and label in order of first appearance, every
label a key of every frame. Here the labels are MapTracker's `cat2id` (ped_crossing 0, divider 1,
boundary 2; centerline 3 where the cache has it), the indices the positions in the exported
pickle, the local indices the order of the exported annotation's class lists (the cache's
instance order within a class), and the ids the cache's `instance_track_id` renumbered per
label, a bijection that keeps "same id, same element".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mapdata.cache import MapCache
from mapdata.cache.format3 import track_id_values
from mapdata.compat.maptr_export_table import ExportTable
from mapdata.errors import InputError

# MapTracker's cat2id (its configs), and the fourth class after them.
MAPTRACKER_LABELS = {"ped_crossing": 0, "divider": 1, "boundary": 2, "centerline": 3}


def cache_track_ids(cache: MapCache) -> dict[str, np.ndarray]:
    """`instance_track_id` by sample id; InputError naming the first sample without ids (a
    cache written before ids were recorded)."""
    columns = cache.read_columns(["sample_id", "instance_track_id"])
    sample_ids = columns.column("sample_id").to_pylist()
    ids = track_id_values(columns, columns.num_rows)
    for sample_id, row in zip(sample_ids, ids, strict=True):
        if row is None:
            raise InputError(
                cache.path,
                sample_id,
                "no instance_track_id (the cache was written before track ids were "
                "recorded); rebuild it with --overwrite to export --tracks",
            )
    return dict(zip(sample_ids, ids, strict=True))  # type: ignore[arg-type]


def maptracker_tracks(
    table: ExportTable, track_ids: Mapping[str, np.ndarray], class_names: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """The track file's object, scenes keyed by the cache's scene id (nuScenes scene token, as
    the pickle's `scene_token`; AV2 log id, its `log_id`), in export order."""
    labels = [MAPTRACKER_LABELS[name] for name in class_names]
    classes = table.instance_class.tolist()
    starts = table.instance_start.tolist()
    scenes: dict[str, dict[str, Any]] = {}
    counters: dict[str, dict[int, dict[int, int]]] = {}
    for position, b in enumerate(table.order):
        scene = table.scene_ids[b]
        entry = scenes.setdefault(scene, {"sample_ids": [], "instance_ids": []})
        renumber = counters.setdefault(scene, {label: {} for label in labels})
        frame: dict[int, dict[int, int]] = {label: {} for label in labels}
        for i, track in zip(
            range(starts[b], starts[b + 1]), track_ids[table.sample_ids[b]].tolist(), strict=True
        ):
            label = labels[classes[i]]
            ids = renumber[label]
            frame[label][len(frame[label])] = ids.setdefault(track, len(ids))
        entry["sample_ids"].append(position)
        entry["instance_ids"].append(frame)
    return scenes
