"""MapTracker's association rule as transcribed: links by raster IoU after the relative pose."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.temporal.maptracker import global_from_gt, instance_mask, maptracker_links, our_links
from mapdata.types import GTConfig, MapClass

CONFIG = GTConfig(num_points=20)


def _moved(sample, dx: float, dyaw: float = 0.0):
    """The same sample seen from an ego moved by dx metres forward and turned by dyaw, with
    its points moved into that frame (as a static map would give them)."""
    step = np.eye(4)
    step[:2, :2] = [[math.cos(dyaw), -math.sin(dyaw)], [math.sin(dyaw), math.cos(dyaw)]]
    step[0, 3] = dx
    points = sample.instance_points.astype(np.float64)
    inverse = np.linalg.inv(step)
    moved = points @ inverse[:3, :3].T + inverse[:3, 3]
    return replace(
        sample, ego2global=sample.ego2global @ step, instance_points=moved.astype(np.float32)
    )


def test_a_frame_and_itself_seen_from_a_moved_ego_link_every_instance_to_itself() -> None:
    sample = synthetic_samples(1, CONFIG)[0]
    later = _moved(sample, 0.0, 0.0)
    assert maptracker_links(sample, later, CONFIG).tolist() == list(range(sample.num_instances))
    turned = _moved(sample, 0.2, 0.01)
    links = maptracker_links(sample, turned, CONFIG)
    assert (links == np.arange(sample.num_instances)).mean() > 0.8


def test_instances_of_another_class_or_far_away_are_never_linked() -> None:
    sample = synthetic_samples(1, CONFIG)[0]
    other = replace(sample, instance_class=((sample.instance_class + 1) % 3).astype(np.int8))
    far = _moved(sample, 500.0)
    far = replace(far, instance_points=sample.instance_points.copy())
    # Far away: the previous frame's points all clip to the ROI's edge, far from the lines.
    links = maptracker_links(sample, far, CONFIG)
    assert (links != np.arange(sample.num_instances)).any()
    assert all(
        sample.instance_class[i] == other.instance_class[j]
        for j, i in enumerate(maptracker_links(sample, other, CONFIG).tolist())
        if i >= 0
    )


def test_small_masks_are_dilated_and_crossings_filled() -> None:
    dot = np.array([[0.0, 0.0], [0.2, 0.0]])
    assert instance_mask(dot, MapClass.DIVIDER, CONFIG).sum() >= 20
    square = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0], [0.0, 0.0]])
    filled = instance_mask(square, MapClass.PED_CROSSING, CONFIG)
    outline = instance_mask(square, MapClass.DIVIDER, CONFIG)
    assert filled.sum() > outline.sum() and filled[60, 110] == 1 and outline[60, 110] == 0


def test_lidar_origin_pose_is_the_lidar_with_x_forward() -> None:
    sample = synthetic_samples(1, CONFIG)[0]
    lidar = np.eye(4)
    lidar[:3, :3] = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # lidar x = ego -y
    posed = replace(sample, ego2global=np.eye(4), lidar2ego=lidar)
    # GT x (forward) = lidar y = ego x.
    assert np.allclose(global_from_gt(posed, "lidar")[:3, 0], [1.0, 0.0, 0.0])


def test_our_links_follow_equal_ids() -> None:
    sample = synthetic_samples(1, CONFIG)[0]
    n = sample.num_instances
    prev = replace(sample, instance_track_id=np.arange(n, dtype=np.int64))
    curr = replace(sample, instance_track_id=np.arange(n, dtype=np.int64)[::-1] + 1)
    links = our_links(prev, curr).tolist()
    assert links == [n - j if j > 0 else -1 for j in range(n)]
