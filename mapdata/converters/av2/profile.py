"""Argoverse 2's profile: MapTR's (x forward, y left, z up) ego-frame 3D annotation, the seven
ring cameras, every 4th frame of the split sorted by time scored, `{log_id}/{timestamp_ns}` ids
(the baseline's token joins them with "_")."""

from __future__ import annotations

from mapdata.converters.profile import DatasetProfile

PROFILE = DatasetProfile(
    name="av2",
    maptr_axes="forward_left",
    maptr_dims=3,
    baseline_origin="ego",
    cameras=(
        "ring_front_center",
        "ring_front_right",
        "ring_front_left",
        "ring_rear_right",
        "ring_rear_left",
        "ring_side_right",
        "ring_side_left",
    ),
    eval_interval=4,
    eval_protocol="every 4th frame of the split sorted by time",
    sample_id_format="{log_id}/{timestamp_ns}",
    maptr_token_separator="_",
)
