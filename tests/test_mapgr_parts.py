"""MapGR trainer parts: mask degradation, sampler, schedule, prediction decoding."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.mapgr.degrade import DegradeConfig, degrade_masks
from mapdata.mapgr.model import MapGROutput
from mapdata.mapgr.predict import decode_predictions
from mapdata.mapgr.sampler import StepSampler
from mapdata.mapgr.schedule import WarmupCosine

ROI = (-30.0, -15.0, 30.0, 15.0)


def _line_mask() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A 1 x 3 x 40 x 20 mask with a vertical divider at column 5 and a boundary at column 15."""
    mask = torch.zeros(1, 3, 40, 20)
    mask[0, 0, :, 5] = 1.0
    mask[0, 2, :, 15] = 1.0
    classes = torch.tensor([[0, 2, -1]])
    points = torch.zeros(1, 3, 5, 2)
    x = torch.linspace(0.0, 1.0, 5)
    points[0, 0, :, 0], points[0, 0, :, 1] = x, 1 - 5.5 / 20
    points[0, 1, :, 0], points[0, 1, :, 1] = x, 1 - 15.5 / 20
    return mask, classes, points


def test_no_degradation_is_identity() -> None:
    mask, classes, points = _line_mask()
    generator = torch.Generator().manual_seed(0)
    out = degrade_masks(mask, classes, points, ROI, DegradeConfig.none(), generator)
    assert torch.equal(out, mask)


def test_instance_dropout_clears_only_the_dropped_instance_channel() -> None:
    mask, classes, points = _line_mask()
    config = DegradeConfig(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    generator = torch.Generator().manual_seed(0)
    out = degrade_masks(mask, classes, points, ROI, config, generator)
    assert float(out.sum()) == 0.0  # both (valid) instances dropped, each in its own channel
    mask[0, 1, :, 5] = 1.0  # a ped-crossing pixel under the divider stays
    out = degrade_masks(mask, classes, points, ROI, config, generator)
    assert torch.equal(out[0, 1], mask[0, 1])
    assert float(out[0, 0].sum()) == 0.0


def _pixel_distances(vertices: np.ndarray, height: int, width: int) -> np.ndarray:
    """Euclidean distance (px) of every pixel centre to the polyline (u, v), brute force."""
    v, u = np.mgrid[0:height, 0:width] + 0.5
    pixels = np.stack([u.ravel(), v.ravel()], axis=1)
    best = np.full(len(pixels), np.inf)
    for start, end in itertools.pairwise(vertices):
        edge = end - start
        t = np.clip(((pixels - start) @ edge) / max(float(edge @ edge), 1e-12), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(pixels - (start + t[:, None] * edge), axis=1))
    return best.reshape(height, width)


@settings(max_examples=40, deadline=None)
@given(
    vertices=st.lists(
        st.tuples(st.floats(0.05, 0.95), st.floats(0.05, 0.95)), min_size=2, max_size=5
    )
)
def test_instance_dropout_clears_near_pixels_and_keeps_far_ones(
    vertices: list[tuple[float, float]],
) -> None:
    """Cleared within 1.5 px of the polyline, kept beyond 4.3 px (a 2 px radius, sampled)."""
    height, width = 40, 20
    mask = torch.ones(1, 1, height, width)
    points = torch.tensor([vertices], dtype=torch.float32)[:, None]  # [1, 1, V, 2] (x, y)
    config = DegradeConfig(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    out = degrade_masks(mask, torch.tensor([[0]]), points, ROI, config, torch.Generator())
    line = np.array([[(1 - y) * width, (1 - x) * height] for x, y in vertices])
    distance = _pixel_distances(line, height, width)
    cleared = out[0, 0].numpy() == 0.0
    assert cleared[distance <= 1.5].all()
    assert not cleared[distance >= 4.3].any()


def test_degradation_is_seeded_and_changes_the_mask() -> None:
    mask, classes, points = _line_mask()
    config = DegradeConfig()
    first = degrade_masks(mask, classes, points, ROI, config, torch.Generator().manual_seed(3))
    again = degrade_masks(mask, classes, points, ROI, config, torch.Generator().manual_seed(3))
    other = degrade_masks(mask, classes, points, ROI, config, torch.Generator().manual_seed(4))
    assert torch.equal(first, again)
    assert not torch.equal(first, other)
    assert not torch.equal(first, mask)
    assert float(first.min()) >= 0.0 and float(first.max()) <= 1.0


def test_pose_jitter_moves_lines_by_about_the_jitter() -> None:
    mask, classes, points = _line_mask()
    config = DegradeConfig(0.0, 0.0, 3.0, 0.0, 0.0, 0.0)  # up to 3 m = 2 columns of 1.5 m
    out = degrade_masks(mask, classes, points, ROI, config, torch.Generator().manual_seed(1))
    column_mass = out[0, 0].sum(0)
    centre = float((column_mass * torch.arange(20)).sum() / column_mass.sum())
    assert abs(centre - 5.0) <= 2.0 + 1e-6
    assert float(out.sum()) > 0


@settings(max_examples=30, deadline=None)
@given(
    num_samples=st.integers(1, 13),
    batch_size=st.integers(1, 5),
    world_size=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
)
def test_sampler_covers_each_epoch_once_and_ranks_are_disjoint(
    num_samples: int, batch_size: int, world_size: int, seed: int
) -> None:
    samplers = [
        StepSampler(num_samples, batch_size, seed, r, world_size) for r in range(world_size)
    ]
    per_epoch = num_samples
    steps = math.ceil(3 * per_epoch / (batch_size * world_size))
    stream = [i for step in range(steps) for s in samplers for i in s.indices(step)]
    for epoch in range(3):
        chunk = stream[epoch * per_epoch : (epoch + 1) * per_epoch]
        assert sorted(chunk) == list(range(num_samples))
    fresh = StepSampler(num_samples, batch_size, seed, 0, world_size)
    assert fresh.indices(steps - 1) == samplers[0].indices(steps - 1)


def test_schedule_warms_up_then_decays_to_min_ratio() -> None:
    schedule = WarmupCosine(total_steps=110, warmup_steps=10, min_ratio=0.01)
    assert schedule(0) == pytest.approx(0.1)
    assert schedule(9) == pytest.approx(1.0)
    assert schedule(10) == pytest.approx(1.0)
    assert schedule(60) == pytest.approx(0.01 + 0.99 * 0.5)
    assert schedule(110) == pytest.approx(0.01)
    assert schedule(500) == pytest.approx(0.01)


def test_decode_predictions_keeps_top_scores_in_metres() -> None:
    logits = torch.full((1, 2, 3), -9.0)
    logits[0, 1, 2] = 3.0  # query 1 is a confident boundary
    logits[0, 0, 0] = 1.0  # query 0 a likely divider
    points = torch.zeros(1, 2, 4, 2)
    points[0, 1] = torch.tensor([[0.5, 0.5], [0.6, 0.5], [0.7, 0.5], [0.8, 0.5]])
    output = MapGROutput([logits], [points], [], [])
    (prediction,) = decode_predictions(output, ["a"], ROI, max_predictions=2)
    assert prediction.sample_id == "a"
    assert prediction.classes.tolist() == [2, 0]
    assert prediction.scores[0] == pytest.approx(1 / (1 + math.exp(-3.0)))
    np.testing.assert_allclose(prediction.polylines[0, :, 0], [0.0, 6.0, 12.0, 18.0], atol=1e-5)
    np.testing.assert_allclose(prediction.polylines[1], np.tile([-30.0, -15.0], (4, 1)))
