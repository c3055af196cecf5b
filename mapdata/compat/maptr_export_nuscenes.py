"""The baseline's nuScenes info pickle (`nuscenes_map_infos_temporal_{split}.pkl`) from a cache.

hustvl/MapTR maptrv2 `tools/maptrv2/custom_nusc_map_converter.py` writes
`{"infos": [...], "metadata": {"version": ...}}`, one dict per sample, read by
`CustomNuScenesOfflineLocalMapDataset.get_data_info`. Translations and rotations are lists
(w, x, y, z quaternions) as in the devkit's tables; `sensor2lidar_*` and `cam_intrinsic` are
numpy arrays; paths are `os.path.join(root, filename)` as the devkit builds them. `can_bus`
(maptr_export_can_bus.py) and `sweeps` (maptr_export_sweeps.py) come from the dataset, not
the cache.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from tqdm import tqdm

from mapdata.compat.maptr_export_poses import quaternions_wxyz, rigid_inverse
from mapdata.compat.maptr_export_table import ExportTable
from mapdata.converters.registry import get_profile

# The baseline's camera_types, in its order (the order the model sees the images in).
NUSCENES_CAMERAS = get_profile("nuscenes").cameras


def _frame_indices(scene_ids: list[str]) -> list[int]:
    """Position of each sample in its scene (samples grouped by scene, in time order)."""
    indices, previous, count = [], None, 0
    for scene in scene_ids:
        count = count + 1 if scene == previous else 0
        indices.append(count)
        previous = scene
    return indices


def nuscenes_infos(
    table: ExportTable,
    annotations: list[dict[str, list[np.ndarray]]],
    root: str,
    version: str,
    *,
    can_bus: np.ndarray,
    sweeps: list[list[dict[str, Any]]],
    progress: bool = False,
) -> dict[str, Any]:
    """The pickle's object: every sample of `table` (in `table.order`) with its annotation,
    can_bus [18] and sweeps (`annotations[row]`, `can_bus[row]`, `sweeps[row]`)."""
    tokens, lidar2ego, locations = table.camera_tokens, table.lidar2ego, table.locations
    prev_ids, next_ids = table.prev_ids, table.next_ids
    if tokens is None or lidar2ego is None or locations is None:
        raise ValueError("a nuScenes export needs a table read with nuscenes=True")
    if prev_ids is None or next_ids is None:
        raise ValueError("a nuScenes export needs a table read with nuscenes=True")
    num_cameras = len(table.camera_names)
    lidar_from_global = rigid_inverse(table.ego2global @ lidar2ego)
    lidar_from_camera = lidar_from_global[:, None] @ table.camera_ego2global @ table.camera_cam2ego
    sensor2lidar_rotation = lidar_from_camera[..., :3, :3].copy()
    sensor2lidar_translation = lidar_from_camera[..., :3, 3].copy()
    s2e_t = table.camera_cam2ego[..., :3, 3].tolist()
    s2e_q = quaternions_wxyz(table.camera_cam2ego).tolist()
    cam_e2g_t = table.camera_ego2global[..., :3, 3].tolist()
    cam_e2g_q = quaternions_wxyz(table.camera_ego2global).tolist()
    cam_stamps = (table.camera_stamps_ns // 1000).tolist()
    l2e_t = lidar2ego[:, :3, 3].tolist()
    l2e_q = quaternions_wxyz(lidar2ego).tolist()
    e2g_t = table.ego2global[:, :3, 3].tolist()
    e2g_q = quaternions_wxyz(table.ego2global).tolist()
    stamps = (table.timestamps_ns // 1000).tolist()
    frame_idx = _frame_indices([table.scene_ids[b] for b in table.order])
    prefix = os.path.join(root, "")  # os.path.join(root, path) for the relative paths
    infos = []
    rows = tqdm(table.order, desc="export_maptr", disable=not progress, unit="sample")
    for position, b in enumerate(rows):
        cams = {}
        paths, sample_tokens = table.camera_paths[b], tokens[b]
        for c in range(num_cameras):
            name = table.camera_names[c]
            cams[name] = {
                "data_path": prefix + paths[c],
                "type": name,
                "sample_data_token": sample_tokens[c],
                "sensor2ego_translation": s2e_t[b][c],
                "sensor2ego_rotation": s2e_q[b][c],
                "ego2global_translation": cam_e2g_t[b][c],
                "ego2global_rotation": cam_e2g_q[b][c],
                "timestamp": cam_stamps[b][c],
                "sensor2lidar_rotation": sensor2lidar_rotation[b, c],
                "sensor2lidar_translation": sensor2lidar_translation[b, c],
                "cam_intrinsic": table.camera_intrinsics[b, c],
            }
        infos.append(
            {
                "lidar_path": prefix + table.lidar_paths[b],
                "token": table.sample_ids[b],
                "prev": prev_ids[b],
                "next": next_ids[b],
                "can_bus": can_bus[b],
                "frame_idx": frame_idx[position],
                "sweeps": sweeps[b],
                "cams": cams,
                "map_location": locations[b],
                "scene_token": table.scene_ids[b],
                "lidar2ego_translation": l2e_t[b],
                "lidar2ego_rotation": l2e_q[b],
                "ego2global_translation": e2g_t[b],
                "ego2global_rotation": e2g_q[b],
                "timestamp": stamps[b],
                "annotation": annotations[b],
            }
        )
    return {"infos": infos, "metadata": {"version": version}}
