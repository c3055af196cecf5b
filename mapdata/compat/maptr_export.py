"""A GT cache as the MapTR code base's info pickle, so its configs train from our GT unchanged.

`export_maptr(cache_dir, root, out)` writes what hustvl/MapTR maptrv2's
`custom_nusc_map_converter.py` / `custom_av2_map_converter.py` write for one split, with the
cache's GT as each sample's `annotation`: per class name (the cache's classes: divider,
ped_crossing, boundary, and centerline when the cache has it) a list of float64 vertex arrays
in MapTR's axes, as those converters write them (nuScenes [K, 2] (x right, y forward) in the
LIDAR_TOP frame; AV2 [K, 3] (x forward, y left, z up) in the ego frame), our instance order
within a class. The cache's GT frame must be the baseline's (nuScenes `--origin lidar`, AV2
`--origin ego`) and its ROI centred; the dataset root must hold the cache's files (nuScenes:
also its tables, for `sweeps`; `can_bus` from the CAN bus expansion). docs/maptr.md lists every
key and the deliberate differences.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mapdata.cache import MapCache
from mapdata.compat.maptr import maptr_layout
from mapdata.compat.maptr_export_av2 import av2_samples
from mapdata.compat.maptr_export_can_bus import CAN_BUS_FOLDER, CanBus, can_bus_vectors
from mapdata.compat.maptr_export_nuscenes import nuscenes_infos
from mapdata.compat.maptr_export_pickle import dump_portable
from mapdata.compat.maptr_export_root import check_root_dir, check_root_files
from mapdata.compat.maptr_export_sweeps import (
    key_lidar_tokens,
    lidar_sweeps,
    read_tables,
    scene_names,
)
from mapdata.compat.maptr_export_table import ExportTable, read_export_table
from mapdata.converters.profile import DatasetProfile
from mapdata.converters.registry import dataset_names, get_profile
from mapdata.errors import InputError


@dataclass(frozen=True)
class ExportSummary:
    """What `export_maptr` wrote."""

    out: Path
    dataset: str
    split: str
    num_samples: int
    num_instances: int
    classes: tuple[str, ...]
    seconds: float
    warnings: tuple[str, ...] = ()


def maptr_annotations(
    table: ExportTable, class_names: tuple[str, ...], dataset: str
) -> list[dict[str, list[np.ndarray]]]:
    """Per sample {class name: [float64 [K, D] vertices in MapTR's axes]} (the profile's axes
    and `maptr_dims`): nuScenes (x right, y forward) = (-y, x), D = 2; AV2 our (x, y, z),
    D = 3. Every class name is a key."""
    profile = get_profile(dataset)
    vertices = table.vertices.astype(np.float64)
    coords = profile.to_maptr_axes(vertices)
    if profile.maptr_dims == 3 and vertices.shape[1] > 2:
        coords = np.column_stack([coords, vertices[:, 2]])
    lines = [coords[a:b] for a, b in itertools.pairwise(table.vertex_start.tolist())]
    classes = table.instance_class.tolist()
    if classes and max(classes) >= len(class_names):
        raise ValueError(f"class id {max(classes)} beyond the cache's classes {class_names}")
    names = [class_names[c] for c in classes]
    starts = table.instance_start.tolist()
    annotations = []
    for b in range(len(table)):
        annotation: dict[str, list[np.ndarray]] = {name: [] for name in class_names}
        for i in range(starts[b], starts[b + 1]):
            annotation[names[i]].append(lines[i])
        annotations.append(annotation)
    return annotations


def _dataset_profile(cache: MapCache) -> DatasetProfile:
    dataset = cache.manifest["dataset"]
    if dataset not in dataset_names():
        known = " or ".join(dataset_names())
        raise InputError(
            cache.path, None, f"no MapTR info pickle for dataset {dataset!r} ({known})"
        )
    profile = get_profile(dataset)
    origin = profile.baseline_origin
    if cache.config.origin != origin:
        raise InputError(
            cache.path,
            None,
            f"the cache's GT frame is origin={cache.config.origin!r}; MapTR's {dataset} "
            f"annotation is in the {origin} frame: convert with --origin {origin}",
        )
    try:
        maptr_layout(dataset, cache.config)
    except ValueError as error:
        raise InputError(cache.path, None, str(error)) from error
    return profile


def _can_bus_warning(bus: CanBus, folder: Path, num_samples: int) -> tuple[str, ...]:
    if not bus.absent:
        return ()
    if not folder.is_dir():
        where = f"no CAN bus expansion at {folder}"
    else:
        shown = ", ".join(bus.absent_scenes[:5]) + (", ..." if len(bus.absent_scenes) > 5 else "")
        where = f"no CAN bus pose data in {folder} for {len(bus.absent_scenes)} scene(s) ({shown})"
    return (f"can_bus is 18 zeros for {bus.absent} of {num_samples} samples: {where}",)


def build_maptr_infos(
    cache: MapCache, root: str, *, can_bus: str | Path | None = None, progress: bool = False
) -> tuple[dict[str, Any], ExportTable, tuple[str, ...]]:
    """The pickle's object for the cache's split (paths joined under `root` as given), the
    table it was built from, and the warnings to show. `root` is checked once the cache is
    read, before the pickle is built (a directory holding the cache's files; for nuScenes also
    the tables of its version, which give the sweeps);
    nuScenes' `can_bus` comes from the expansion folder `can_bus` (default ROOT/can_bus)."""
    profile = _dataset_profile(cache)
    if profile.name != "nuscenes" and can_bus is not None:
        raise InputError(
            can_bus, None, f"--can-bus is for nuScenes caches; this one is {profile.name}"
        )
    if profile.name == "nuscenes":  # the two pickle layouts are the baseline's, one per dataset
        options = cache.manifest.get("source_options") or {}
        if "version" not in options:
            raise InputError(
                cache.path,
                None,
                "the manifest records no nuScenes version (source_options.version), which "
                "the pickle's metadata needs; rebuild the cache with this mapdata",
            )
        folder = Path(can_bus) if can_bus is not None else Path(root) / CAN_BUS_FOLDER
        if can_bus is not None and not folder.is_dir():
            raise InputError(folder, None, "--can-bus is not a directory (the CAN bus expansion)")
        table = read_export_table(cache, profile.cameras, nuscenes=True)
        check_root_dir(root)
        tables = read_tables(root, str(options["version"]))
        key_lidar = key_lidar_tokens(tables, table)  # the cache's samples are the tables'
        check_root_files(root, table)
        sweeps = lidar_sweeps(tables, table, key_lidar, root)
        stamps = (table.timestamps_ns // 1000).tolist()
        bus = can_bus_vectors(folder, scene_names(tables, table), stamps, table.sample_ids)
        annotations = maptr_annotations(table, cache.config.classes, profile.name)
        infos = nuscenes_infos(
            table,
            annotations,
            root,
            str(options["version"]),
            can_bus=bus.vectors,
            sweeps=sweeps,
            progress=progress,
        )
        return infos, table, _can_bus_warning(bus, folder, len(table))
    table = read_export_table(cache, profile.cameras, nuscenes=False)
    check_root_dir(root)
    check_root_files(root, table)
    annotations = maptr_annotations(table, cache.config.classes, profile.name)
    return av2_samples(table, annotations, root, progress=progress), table, ()


@contextlib.contextmanager
def _without_gc() -> Iterator[None]:
    """The cyclic garbage collector paused: building ~100 objects per sample (no cycles)
    otherwise triggers full collections that rescan them all, up to a third of the time."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def export_maptr(
    cache_dir: str | Path,
    root: str,
    out: str | Path,
    *,
    can_bus: str | Path | None = None,
    progress: bool = False,
) -> ExportSummary:
    """Write the info pickle of `cache_dir` to `out` (atomically: a temporary file renamed)."""
    started = time.perf_counter()
    cache = MapCache(cache_dir)
    out = Path(out)
    temporary = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    with _without_gc():
        infos, table, warnings = build_maptr_infos(cache, root, can_bus=can_bus, progress=progress)
        try:
            with open(temporary, "wb") as f:
                dump_portable(infos, f)
            os.replace(temporary, out)
        finally:
            temporary.unlink(missing_ok=True)
    manifest = cache.manifest
    return ExportSummary(
        out=out,
        dataset=str(manifest["dataset"]),
        split=str(manifest["split"]),
        num_samples=len(table),
        num_instances=len(table.instance_class),
        classes=tuple(manifest["config"]["classes"]),
        seconds=time.perf_counter() - started,
        warnings=warnings,
    )
