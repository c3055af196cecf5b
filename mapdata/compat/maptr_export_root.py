"""The dataset root an info-pickle export points at, checked before the pickle is built.

The pickle joins `root` in front of every image and lidar path; a root that does not exist,
has lost files, or is another dataset's would give a pickle whose paths all dangle. The rule:
the root is a directory, and every lidar and camera file of every cached sample exists under it
(one `stat` per file: ~7 per sample, about a second for a full nuScenes split on a local disk).
"""

from __future__ import annotations

import os

from mapdata.compat.maptr_export_table import ExportTable
from mapdata.errors import InputError

SHOWN_MISSING = 3  # missing files named in the error


def check_root_dir(root: str) -> None:
    """InputError unless `root` is a directory."""
    if not os.path.isdir(root):
        what = "is not a directory" if os.path.exists(root) else "does not exist"
        raise InputError(root, None, f"--root {what}")


def check_root_files(root: str, table: ExportTable) -> None:
    """InputError unless every lidar and camera file of `table` exists under `root`."""
    prefix = os.path.join(root, "")
    missing: list[tuple[str, str]] = []
    total = 0
    for b in table.order:
        for path in (table.lidar_paths[b], *table.camera_paths[b]):
            total += 1
            if not os.path.isfile(prefix + path):
                missing.append((table.sample_ids[b], path))
    if missing:
        shown = ", ".join(f"{path} (sample {sample})" for sample, path in missing[:SHOWN_MISSING])
        raise InputError(
            root,
            missing[0][0],
            f"{len(missing)} of {total} lidar and camera files of the cache are missing under "
            f"--root (first: {shown}); give the root the cache was converted from",
        )
