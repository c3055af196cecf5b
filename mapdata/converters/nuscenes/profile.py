"""nuScenes' profile: MapTR's (x right, y forward) lidar-frame 2D annotation, six cameras,
every key frame scored, the sample token as the sample id."""

from __future__ import annotations

from mapdata.converters.profile import DatasetProfile

PROFILE = DatasetProfile(
    name="nuscenes",
    maptr_axes="right_forward",
    maptr_dims=2,
    baseline_origin="lidar",
    cameras=(
        "CAM_FRONT",
        "CAM_FRONT_RIGHT",
        "CAM_FRONT_LEFT",
        "CAM_BACK",
        "CAM_BACK_LEFT",
        "CAM_BACK_RIGHT",
    ),
    eval_interval=1,
    eval_protocol="every key frame",
    sample_id_format="{sample_token}",
)
