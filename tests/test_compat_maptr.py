"""MapTRv2 adapter: layouts, axes, orderings tensor, and its one-channel BEV mask."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mapdata.compat.maptr import maptr_layout, maptr_mask, maptr_targets
from mapdata.sample import make_sample
from mapdata.types import PAD_VALUE, GTConfig, MapClass, MapInstance, MapSample

CONFIG = GTConfig()


def _sample(dataset: str, instances: list[MapInstance], config: GTConfig = CONFIG) -> MapSample:
    return make_sample(
        sample_id="s",
        dataset=dataset,
        split="val",
        scene_id="scene",
        location="here",
        timestamp_ns=0,
        ego2global=np.eye(4),
        lidar2ego=None,
        cameras=[],
        instances=instances,
        config=config,
    )


def test_default_layouts_are_the_maptrv2_configs() -> None:
    nuscenes = maptr_layout("nuscenes", CONFIG)
    assert nuscenes.pc_range == (-15.0, -30.0, 15.0, 30.0)
    assert nuscenes.canvas_size == (200, 100) and nuscenes.patch_size == (60.0, 30.0)
    av2 = maptr_layout("av2", CONFIG)
    assert av2.pc_range == (-30.0, -15.0, 30.0, 15.0)
    assert av2.canvas_size == (100, 200) and av2.patch_size == (30.0, 60.0)
    with pytest.raises(ValueError, match="centred"):
        maptr_layout("av2", GTConfig(roi=(0.0, -15.0, 60.0, 15.0)))
    with pytest.raises(ValueError, match="no MapTRv2 layout"):
        maptr_layout("kitti", CONFIG)


def test_axes_hand_example() -> None:
    point = np.array([[10.0, 2.0]])  # 10 m forward, 2 m left
    assert maptr_layout("nuscenes", CONFIG).from_gt_frame(point).tolist() == [[-2.0, 10.0]]
    assert maptr_layout("av2", CONFIG).from_gt_frame(point).tolist() == [[10.0, 2.0]]


BOUNDARY = MapInstance(MapClass.BOUNDARY, np.array([[-5.0, 3.0], [5.0, 4.0], [12.0, 8.0]]))
DIVIDER = MapInstance(MapClass.DIVIDER, np.array([[0.0, 0.0], [10.0, 0.0]]))
CROSSING = MapInstance(
    MapClass.PED_CROSSING,
    np.array([[20.0, -2.0], [20.0, 2.0], [23.0, 2.0], [23.0, -2.0], [20.0, -2.0]]),
    closed=True,
)


def test_targets_shapes_order_and_padding() -> None:
    sample = _sample("nuscenes", [BOUNDARY, CROSSING, DIVIDER])
    targets = maptr_targets(sample, CONFIG)
    assert targets.labels.tolist() == [0, 1, 2]  # grouped by class, as MapTRv2 builds them
    assert targets.orderings.shape == (3, 19, 20, 2)
    divider = targets.orderings[0].numpy()
    # forward then reversed, in (x right, y forward): the divider runs straight ahead.
    np.testing.assert_allclose(divider[0, :, 0], 0.0)
    np.testing.assert_allclose(divider[0, [0, -1], 1], [0.0, 10.0], atol=1e-5)
    np.testing.assert_array_equal(divider[1], divider[0][::-1])
    assert (divider[2:] == PAD_VALUE).all()
    crossing = targets.orderings[1].numpy()
    assert (crossing[:4] != PAD_VALUE).all() and (crossing[4:] == PAD_VALUE).all()
    np.testing.assert_allclose(crossing[0, 0], [2.0, 20.0], atol=1e-5)  # (-y, x) of (20, -2)


def test_ordering_is_a_read_time_argument() -> None:
    """`ordering` is chosen by the reader, not stored in the config (issue 14, item 2)."""
    sample = _sample("nuscenes", [BOUNDARY, CROSSING, DIVIDER])
    default = maptr_targets(sample, CONFIG)
    full = maptr_targets(sample, CONFIG, ordering="full")
    assert full.orderings.shape == (3, 38, 20, 2)
    # The divider's forward and reversed orderings are the same in both modes.
    np.testing.assert_array_equal(full.orderings[0, :2], default.orderings[0, :2])
    with pytest.raises(ValueError, match="ordering"):
        maptr_targets(sample, CONFIG, ordering="v4")


def test_mask_hand_example_nuscenes() -> None:
    layout = maptr_layout("nuscenes", CONFIG)
    mask = maptr_mask([np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])], layout)
    assert mask.shape == (1, 200, 100) and mask.dtype == np.uint8
    # (0, 0) -> pixel (col 50, row 100); 10 m forward -> row trunc(100 + 33.3) = 133.
    assert mask[0, 100:134, 50].all()
    # OpenCV (5.1, the pinned version) draws thickness 3 as 5 px across, with round caps.
    assert mask[0, 120, 48:53].all() and not mask[0, 120, [47, 53]].any()
    assert mask[0, 98, 50] == 1 and not mask[0, 97, :].any() and not mask[0, 136, :].any()


@pytest.mark.parametrize("dataset", ["nuscenes", "av2"])
def test_mask_matches_ours_up_to_axes_and_truncation(dataset: str) -> None:
    merged = dataclasses.replace(CONFIG, merged_mask=True)
    sample = _sample(dataset, [BOUNDARY, DIVIDER, CROSSING], merged)
    theirs = maptr_targets(sample, merged).mask.numpy()[0].astype(bool)
    ours = sample.mask[0].astype(bool)  # row 0 front, column 0 left
    # nuScenes: their rows grow forward, columns to the right; AV2: rows grow to the left,
    # columns forward.
    ours_in_their_axes = ours[::-1] if dataset == "nuscenes" else ours.T[::-1, ::-1]
    assert theirs.shape == ours_in_their_axes.shape
    iou = (theirs & ours_in_their_axes).sum() / (theirs | ours_in_their_axes).sum()
    assert iou > 0.5
    # Their OpenCV thick lines are wider than our disk-widened ones: ours lie inside theirs.
    assert (ours_in_their_axes & theirs).sum() >= 0.9 * ours_in_their_axes.sum()
