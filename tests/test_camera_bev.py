"""The camera BEV encoder's geometry: a cell's sampling point is ego2img's projection of its
ground point, the gathered bilinear sampling equals grid_sample, a painted ground point lights up
its own BEV cell, points behind a camera or outside its image are not seen, and the encoder
gives the decoder's BEV shape with gradients reaching the backbone."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from torch import nn

from mapdata.mapgr.camera_bev import (
    CameraBEVEncoder,
    bev_cell_centres,
    project_ground,
    sample_features,
)
from mapdata.mapgr.config import ModelConfig
from mapdata.mapgr.model import build_model

ROI = (-30.0, -15.0, 30.0, 15.0)
MASK_SHAPE = (40, 20)  # 1.5 m cells
IMAGE = (60, 100)  # H, W


def _camera(yaw: float, height: float = 1.5, focal: float = 50.0) -> np.ndarray:
    """ego2img of a pinhole camera at `height` above the GT origin looking along `yaw`."""
    c, s = math.cos(yaw), math.sin(yaw)
    # Camera axes (x right, y down, z forward) in GT coordinates (x forward, y left, z up).
    forward, right, down = np.array([c, s, 0.0]), np.array([s, -c, 0.0]), np.array([0, 0, -1.0])
    cam_from_gt = np.eye(4)
    cam_from_gt[:3, :3] = np.stack([right, down, forward])
    cam_from_gt[:3, 3] = -cam_from_gt[:3, :3] @ np.array([0.0, 0.0, height])
    projection = np.eye(4)
    projection[:3, :3] = [[focal, 0, IMAGE[1] / 2 - 0.5], [0, focal, IMAGE[0] / 2 - 0.5], [0, 0, 1]]
    return projection @ cam_from_gt


def _ego2img(*yaws: float) -> torch.Tensor:
    return torch.tensor(np.stack([_camera(yaw) for yaw in yaws]), dtype=torch.float32)[None]


class _PixelBackbone(nn.Module):
    """The image itself as the feature map (stride 1): what the view transform samples is
    then what the camera saw."""

    stride = 1

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return images.float()


def test_cell_centres_follow_the_mask_layout() -> None:
    centres = bev_cell_centres(ROI, MASK_SHAPE)
    assert centres.shape == (*MASK_SHAPE, 2)
    # Row 0 is the front edge (x_max), column 0 the left edge (y_max); 1.5 m cells.
    assert torch.allclose(centres[0, 0], torch.tensor([29.25, 14.25]))
    assert torch.allclose(centres[-1, -1], torch.tensor([-29.25, -14.25]))


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-math.pi, math.pi),
    st.floats(-25, 25),
    st.floats(-12, 12),
    st.floats(-2.5, 0.5),
)
def test_projection_is_ego2img(yaw: float, x: float, y: float, ground_z: float) -> None:
    ego2img = _ego2img(yaw)
    pixels, valid = project_ground(torch.tensor([[x, y]]), torch.tensor([ground_z]), ego2img, IMAGE)
    point = ego2img[0, 0].double().numpy() @ np.array([x, y, ground_z, 1.0])
    expected_valid = point[2] > 0.1
    if expected_valid:
        uv = point[:2] / point[2]
        np.testing.assert_allclose(pixels[0, 0, 0].numpy(), uv, rtol=1e-4, atol=1e-2)
        edges = np.array([uv[0] + 0.5, IMAGE[1] - 0.5 - uv[0], uv[1] + 0.5, IMAGE[0] - 0.5 - uv[1]])
        assume(np.abs(edges).min() > 1e-3)  # float32 vs float64 exactly at an image edge
        expected_valid = bool((edges > 0).all())
    assert bool(valid[0, 0, 0]) == expected_valid


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([1, 2, 4]))
def test_gathered_sampling_equals_grid_sample(seed: int, stride: int) -> None:
    generator = torch.Generator().manual_seed(seed)
    batch, cameras, channels, height, width, points = 2, 3, 5, 7, 9, 30
    features = torch.randn(batch, cameras, channels, height, width, generator=generator)
    # Pixels over the image and a little beyond it (zero padding counts there).
    pixels = torch.rand(batch, cameras, points, 2, generator=generator)
    pixels = pixels * torch.tensor([width * stride + 4.0, height * stride + 4.0]) - 2.0
    valid = torch.rand(batch, cameras, points, generator=generator) < 0.6
    mean, count = sample_features(features, pixels, valid, stride)
    grid = (2 * pixels + 1) / torch.tensor([width * stride, height * stride]) - 1
    reference = F.grid_sample(
        features.flatten(0, 1), grid.flatten(0, 1)[:, None], align_corners=False
    ).reshape(batch, cameras, channels, points)
    weight = valid[:, :, None].float()
    expected = (reference * weight).sum(1) / weight.sum(1).clamp(min=1)
    torch.testing.assert_close(mean, expected.transpose(1, 2), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(count, valid.sum(1).float())


def _encoder(**options: int) -> CameraBEVEncoder:
    return CameraBEVEncoder(ROI, MASK_SHAPE, 16, image_channels=(8,), **options)


def test_a_painted_ground_point_lights_up_its_cell() -> None:
    encoder = _encoder(bev_stride=1, ipm_stride=1)
    encoder.backbone = _PixelBackbone()
    ego2img = _ego2img(0.0, math.pi / 2)  # a front camera and a left one
    # Ground points at cell centres: (11.25, -3.75) is cell (12, 12), (0.75, 9.75) cell (19, 3).
    for camera, (x, y) in ((0, (11.25, -3.75)), (1, (0.75, 9.75))):
        point = ego2img[0, camera].double().numpy() @ np.array([x, y, 0.0, 1.0])
        u, v = (point[:2] / point[2]).round().astype(int)
        images = torch.zeros(1, 2, 3, *IMAGE)
        images[0, camera, :, v, u] = 255.0
        batch = {"images": images, "ego2img": ego2img, "ground_z": torch.zeros(1)}
        sampled, seen = encoder.view_transform(images, batch, IMAGE)
        brightest = divmod(int(sampled[0, 0].argmax()), MASK_SHAPE[1])
        # The cell of (x, y): row from the front edge, column from the left edge (1.5 m cells).
        expected = (int((30.0 - x) // 1.5), int((15.0 - y) // 1.5))
        assert brightest == expected
        assert seen[0, 0, expected[0], expected[1]] >= 1


def test_cells_behind_or_beside_a_camera_are_not_seen() -> None:
    encoder = _encoder(bev_stride=1, ipm_stride=1)
    encoder.backbone = _PixelBackbone()
    images = torch.full((1, 1, 3, *IMAGE), 100.0)
    batch = {"images": images, "ego2img": _ego2img(0.0), "ground_z": torch.zeros(1)}
    sampled, seen = encoder.view_transform(images, batch, IMAGE)
    centres = bev_cell_centres(ROI, MASK_SHAPE)
    behind = centres[..., 0] < 0
    assert bool((seen[0, 0][behind] == 0).all()) and bool((sampled[0, 0][behind] == 0).all())
    ahead = (centres[..., 0] > 5) & (centres[..., 1].abs() < 1)
    assert bool((seen[0, 0][ahead] == 1).all())
    assert torch.allclose(sampled[0, 0][ahead], torch.tensor(100.0))


def test_encoder_gives_the_decoders_bev_and_trains_the_backbone() -> None:
    config = ModelConfig(
        embed_dims=32,
        num_queries=4,
        num_layers=2,
        num_heads=4,
        ffn_dims=32,
        grl_hidden=32,
        grg_embed_dims=32,
        global_layers=1,
        input="cameras",
        image_channels=(8, 16),
        image_blocks=1,
        image_stem_stride=2,
        image_feature_channels=16,
    )
    model = build_model(config, MASK_SHAPE, 3, ROI)
    generator = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (2, 2, 3, 61, 99), generator=generator, dtype=torch.uint8)
    ego2img = _ego2img(0.0, math.pi).expand(2, -1, -1, -1)
    batch = {"images": images, "ego2img": ego2img, "ground_z": torch.tensor([0.0, -0.2])}
    bev = model.encoder(batch)
    assert bev.shape == (2, 32, MASK_SHAPE[0] // 4, MASK_SHAPE[1] // 4)
    output = model(batch)
    (output.points[-1].sum() + output.map_logits[0].sum()).backward()
    assert model.encoder.backbone.stride == 8
    first = model.encoder.backbone.stem[0].weight
    assert first.grad is not None and float(first.grad.abs().sum()) > 0
