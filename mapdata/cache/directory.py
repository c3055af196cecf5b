"""A cache directory's files against its manifest: what is listed, what is stray, what is done."""

from __future__ import annotations

from pathlib import Path

from mapdata.cache.manifest import Manifest, shard_index
from mapdata.cache.shards import read_shard_index


def cache_files(out_dir: Path) -> list[Path]:
    """Shard files and leftover temporary files in a cache directory, sorted by name."""
    found = []
    for entry in sorted(out_dir.iterdir()):
        name = entry.name
        if shard_index(name) is not None or (name.startswith(".") and name.endswith(".tmp")):
            found.append(entry)
    return found


def remove_unlisted_files(out_dir: Path, manifest: Manifest) -> list[str]:
    """Delete shard and temporary files the manifest does not list (left by a killed run:
    written, or renamed into place, but never listed); returns their names. Only the one
    process that owns the manifest may call this, with no writer running."""
    listed = {shard.file for shard in manifest.shards}
    removed = []
    for path in cache_files(out_dir):
        if path.name not in listed:
            path.unlink()
            removed.append(path.name)
    return removed


def done_ids_by_scene(out_dir: Path, manifest: Manifest) -> dict[str, set[str]]:
    """Sample ids of every listed shard, by scene id (for resume)."""
    by_scene: dict[str, set[str]] = {}
    for info in manifest.shards:
        table = read_shard_index(out_dir / info.file, info)
        ids = table.column("sample_id").to_pylist()
        scenes = table.column("scene_id").to_pylist()
        for sample_id, scene_id in zip(ids, scenes, strict=True):
            by_scene.setdefault(scene_id, set()).add(sample_id)
    return by_scene
