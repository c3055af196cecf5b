"""The baseline's AV2 info pickle (`av2_map_infos_{split}.pkl`) from a cache.

hustvl/MapTR maptrv2 `tools/maptrv2/custom_av2_map_converter.py` writes `{"samples": [...]}`,
one dict per lidar sweep with all seven ring cameras, read by
`CustomAV2OfflineLocalMapDataset.get_data_info`: numpy poses (`e2g_rotation` a [3, 3] matrix),
per camera the image path, K, `extrinsics` = camera_from_ego [4, 4] and the ego pose at the
image's own timestamp; `timestamp` the sweep's nanoseconds as a str, `token` log_id + "_" +
timestamp, `sample_idx` the running index the converter adds. Paths are
`os.path.join(root, path)` (the baseline writes them under its `--data-root`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from tqdm import tqdm

from mapdata.compat.maptr_export_poses import rigid_inverse
from mapdata.compat.maptr_export_table import ExportTable
from mapdata.converters.registry import get_profile

# The baseline's CAM_NAMES, in its order (the order the model sees the images in).
AV2_CAMERAS = get_profile("av2").cameras


def av2_samples(
    table: ExportTable,
    annotations: list[dict[str, list[np.ndarray]]],
    root: str,
    *,
    progress: bool = False,
) -> dict[str, Any]:
    """The pickle's object: every sample of `table` (in `table.order`) with its annotation
    (`annotations[row]`)."""
    num_cameras = len(table.camera_names)
    extrinsics = rigid_inverse(table.camera_cam2ego)
    cam_rotation = table.camera_ego2global[..., :3, :3].copy()
    cam_translation = table.camera_ego2global[..., :3, 3].copy()
    rotation = table.ego2global[:, :3, :3].copy()
    translation = table.ego2global[:, :3, 3].copy()
    prefix = os.path.join(root, "")  # os.path.join(root, path) for the relative paths
    samples = []
    rows = tqdm(table.order, desc="export_maptr", disable=not progress, unit="sample")
    for position, b in enumerate(rows):
        paths = table.camera_paths[b]
        cams = {
            table.camera_names[c]: {
                "img_fpath": prefix + paths[c],
                "intrinsics": table.camera_intrinsics[b, c],
                "extrinsics": extrinsics[b, c],
                "e2g_translation": cam_translation[b, c],
                "e2g_rotation": cam_rotation[b, c],
            }
            for c in range(num_cameras)
        }
        log_id = table.scene_ids[b]
        timestamp = str(int(table.timestamps_ns[b]))
        samples.append(
            {
                "e2g_translation": translation[b],
                "e2g_rotation": rotation[b],
                "cams": cams,
                "lidar_path": prefix + table.lidar_paths[b],
                "timestamp": timestamp,
                "log_id": log_id,
                "token": f"{log_id}_{timestamp}",
                "annotation": annotations[b],
                "sample_idx": position,
            }
        )
    return {"samples": samples}
