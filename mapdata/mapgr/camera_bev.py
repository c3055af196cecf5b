"""The camera BEV encoder: a small image backbone and inverse perspective mapping onto the BEV.

Every BEV sampling cell's centre, put on the ground plane (z = the batch's `ground_z` in the GT
frame), is projected into every camera with the batch's `ego2img`; the image features there are
sampled bilinearly (`grid_sample`) and averaged over the cameras that see the point (in front
of the camera, inside the image). A small BEV CNN then brings the sampled grid to the decoder's
BEV shape (`mask_shape / bev_stride`, laid out like the mask) and adds a positional embedding.

Pixel convention: `ego2img` gives OpenCV pixel coordinates (pixel (0, 0)'s centre at (0, 0)).
The backbone downsamples only with k x k stride-k convolutions on images padded to a multiple
of its stride, so feature cell j covers input pixels [s j, s j + s) exactly: pixel u lies at
feature coordinate (u + 0.5) / s - 0.5 (grid_sample's `align_corners=False` convention).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from mapdata.mapgr.bev import BEVEncoder

# A point this close to a camera's image plane (or behind it) is not seen by it (metres of depth).
MIN_DEPTH = 0.1
# Per-channel statistics the uint8 RGB images are normalized with (ImageNet's; no weights used).
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


def _norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(8 if channels % 8 == 0 else 1, channels)


class _Stage(nn.Module):
    """Downsample by 2 (a 2 x 2 stride-2 conv, pixel-aligned), then residual 3 x 3 blocks."""

    def __init__(self, in_channels: int, channels: int, blocks: int) -> None:
        super().__init__()
        self.down = nn.Sequential(
            nn.Conv2d(in_channels, channels, 2, stride=2, bias=False),
            _norm(channels),
            nn.ReLU(inplace=True),
        )
        self.blocks = nn.ModuleList(
            nn.Sequential(
                nn.Conv2d(channels, channels, 3, padding=1, bias=False),
                _norm(channels),
                nn.ReLU(inplace=True),
                nn.Conv2d(channels, channels, 3, padding=1, bias=False),
                _norm(channels),
            )
            for _ in range(blocks)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.down(x)
        for block in self.blocks:
            x = F.relu(x + block(x))
        return x


class ImageBackbone(nn.Module):
    """A ResNet-shaped CNN trained from scratch: an optional stem (a `stem_stride` x
    `stem_stride` conv of that stride, like ResNet's stride-4 stem), then one stage per entry of
    `channels`, each halving the resolution; output stride stem_stride * 2 ** len(channels),
    `out_channels` channels."""

    def __init__(
        self, channels: Sequence[int], blocks: int, out_channels: int, stem_stride: int = 1
    ) -> None:
        super().__init__()
        if not channels or stem_stride not in (1, 2, 4, 8):
            raise ValueError("ImageBackbone: at least one stage, stem_stride 1, 2, 4 or 8")
        previous = 3
        self.stem: nn.Module = nn.Identity()
        if stem_stride > 1:
            self.stem = nn.Sequential(
                nn.Conv2d(3, channels[0], stem_stride, stride=stem_stride, bias=False),
                _norm(channels[0]),
                nn.ReLU(inplace=True),
            )
            previous = channels[0]
        stages = []
        for width in channels:
            stages.append(_Stage(previous, width, blocks))
            previous = width
        self.stages = nn.Sequential(*stages)
        self.neck = nn.Conv2d(previous, out_channels, 1)
        self.stride = stem_stride * 2 ** len(channels)
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1) * 255, persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1) * 255, persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 (or float 0..255) RGB [N, 3, H, W] -> features [N, C, ceil(H/s), ceil(W/s)]."""
        x = (images.float() - self.mean) / self.std
        height, width = x.shape[-2:]
        pad_h, pad_w = -height % self.stride, -width % self.stride
        if pad_h or pad_w:  # right / bottom only: pixel (0, 0) stays where it is
            x = F.pad(x, (0, pad_w, 0, pad_h))
        return self.neck(self.stages(self.stem(x)))


def bev_cell_centres(
    roi: tuple[float, float, float, float], shape: tuple[int, int]
) -> torch.Tensor:
    """(x, y) in metres of the centres of a [H, W] grid over the ROI laid out like the mask
    (row 0 at x_max, column 0 at y_max): float32 [H, W, 2]."""
    x_min, y_min, x_max, y_max = roi
    height, width = shape
    rows = (torch.arange(height, dtype=torch.float64) + 0.5) / height
    cols = (torch.arange(width, dtype=torch.float64) + 0.5) / width
    x = x_max - rows * (x_max - x_min)
    y = y_max - cols * (y_max - y_min)
    grid = torch.stack(torch.meshgrid(x, y, indexing="ij"), dim=-1)
    return grid.float()


def project_ground(
    centres: torch.Tensor,
    ground_z: torch.Tensor,
    ego2img: torch.Tensor,
    image_size: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixels of ground points in every camera and whether each camera sees them.

    centres [P, 2] (x, y metres), ground_z [B], ego2img [B, N, 4, 4], image_size (H, W) of the
    images ego2img maps to -> pixels [B, N, P, 2] (u, v) and valid bool [B, N, P] (depth >
    MIN_DEPTH and the pixel centre inside the image)."""
    batch = ego2img.shape[0]
    points = centres.to(ego2img.dtype)
    count = points.shape[0]
    xyz1 = torch.cat(
        [
            points[None].expand(batch, count, 2),
            ground_z.to(ego2img.dtype)[:, None, None].expand(batch, count, 1),
            points.new_ones(batch, count, 1),
        ],
        dim=-1,
    )  # [B, P, 4]
    projected = torch.einsum("bnij,bpj->bnpi", ego2img, xyz1)
    depth = projected[..., 2]
    pixels = projected[..., :2] / depth.clamp(min=MIN_DEPTH)[..., None]
    height, width = image_size
    inside = (
        (pixels[..., 0] >= -0.5)
        & (pixels[..., 0] < width - 0.5)
        & (pixels[..., 1] >= -0.5)
        & (pixels[..., 1] < height - 0.5)
    )
    return pixels, (depth > MIN_DEPTH) & inside


def sample_features(
    features: torch.Tensor, pixels: torch.Tensor, valid: torch.Tensor, stride: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Bilinear samples of image features at the seen pixels, averaged over the cameras.

    features [B, N, C, h, w] (cell j covering pixels [s j, s j + s)), pixels [B, N, P, 2] (u, v),
    valid [B, N, P] -> mean [B, P, C] over the cameras with `valid` (0 where none) and their
    count [B, P]. Equal to `grid_sample(align_corners=False, padding_mode="zeros")` at
    gx = (2 u + 1) / (w s) - 1, but only the (camera, cell) pairs that see each other are
    gathered (a cell is seen by one or two of six cameras, so this is 3-6 x less work).
    """
    batch, cameras, channels, height, width = features.shape
    points = pixels.shape[2]
    b, n, p = valid.nonzero(as_tuple=True)
    seen = pixels[b, n, p]
    fx = (seen[:, 0] + 0.5) / stride - 0.5
    fy = (seen[:, 1] + 0.5) / stride - 0.5
    x0, y0 = fx.floor(), fy.floor()
    wx, wy = (fx - x0)[:, None], (fy - y0)[:, None]
    table = features.permute(0, 1, 3, 4, 2).reshape(-1, channels)
    base = (b * cameras + n) * height
    total = features.new_zeros(batch * points, channels)
    for dy, weight_y in ((0, 1 - wy), (1, wy)):
        for dx, weight_x in ((0, 1 - wx), (1, wx)):
            xi, yi = x0.long() + dx, y0.long() + dy
            inside = ((xi >= 0) & (xi < width) & (yi >= 0) & (yi < height))[:, None]
            index = (base + yi.clamp(0, height - 1)) * width + xi.clamp(0, width - 1)
            value = table.index_select(0, index) * (weight_x * weight_y * inside).to(table.dtype)
            total = total.index_add(0, b * points + p, value)
    count = valid.sum(1).reshape(batch * points, 1).to(total.dtype)
    mean = total / count.clamp(min=1.0)
    return mean.reshape(batch, points, channels), count.reshape(batch, points)


class CameraBEVEncoder(BEVEncoder):
    """Multi-camera images -> BEV features by inverse perspective mapping of the ground plane.

    Reads the batch's "images" (uint8 [B, N, 3, H, W]), "ego2img" ([B, N, 4, 4]) and
    "ground_z" ([B]). `ipm_stride`: the sampling grid is `mask_shape / ipm_stride` (finer than
    the BEV, so near cells average several image samples); the BEV CNN then downsamples by
    `bev_stride / ipm_stride` to the decoder's BEV.
    """

    def __init__(
        self,
        roi: tuple[float, float, float, float],
        mask_shape: tuple[int, int],
        embed_dims: int,
        *,
        bev_stride: int = 4,
        ipm_stride: int = 2,
        image_channels: Sequence[int] = (32, 64, 128),
        image_blocks: int = 1,
        image_stem_stride: int = 1,
        feature_channels: int = 64,
        hidden_channels: int = 64,
    ) -> None:
        super().__init__()
        if bev_stride not in (1, 2, 4, 8) or ipm_stride not in (1, 2, 4, 8):
            raise ValueError("CameraBEVEncoder: bev_stride and ipm_stride must be 1, 2, 4 or 8")
        if bev_stride % ipm_stride:
            raise ValueError(
                f"CameraBEVEncoder: ipm_stride {ipm_stride} must divide bev_stride {bev_stride}"
            )
        self.embed_dims = embed_dims
        height, width = mask_shape
        self.sample_shape = (-(-height // ipm_stride), -(-width // ipm_stride))
        self.register_buffer(
            "centres", bev_cell_centres(roi, self.sample_shape).reshape(-1, 2), persistent=False
        )
        self.backbone = ImageBackbone(
            image_channels, image_blocks, feature_channels, image_stem_stride
        )
        layers: list[nn.Module] = []
        channels = feature_channels
        for _ in range((bev_stride // ipm_stride).bit_length() - 1):
            layers += [
                nn.Conv2d(channels, hidden_channels, 3, stride=2, padding=1),
                _norm(hidden_channels),
                nn.ReLU(inplace=True),
            ]
            channels = hidden_channels
        layers += [
            nn.Conv2d(channels, hidden_channels, 3, padding=1),
            _norm(hidden_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden_channels, embed_dims, 1),
        ]
        self.bev_net = nn.Sequential(*layers)
        self.bev_shape = (-(-height // bev_stride), -(-width // bev_stride))
        self.position = nn.Parameter(torch.zeros(1, embed_dims, *self.bev_shape))
        nn.init.normal_(self.position, std=0.02)

    def view_transform(
        self, features: torch.Tensor, batch: Mapping[str, Any], image_size: tuple[int, int]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Image features [B, N, C, h, w] -> sampled BEV [B, C, Hs, Ws] (mean over the cameras
        that see each cell; 0 where none does) and the count of those cameras [B, 1, Hs, Ws]."""
        pixels, valid = project_ground(
            self.centres, batch["ground_z"], batch["ego2img"].float(), image_size
        )
        mean, seen = sample_features(features, pixels, valid, self.backbone.stride)
        shape = (features.shape[0], -1, *self.sample_shape)
        return mean.transpose(1, 2).reshape(shape), seen.reshape(shape)

    def forward(self, batch: Mapping[str, Any]) -> torch.Tensor:
        images = batch["images"]
        if images.ndim != 5 or images.shape[2] != 3:
            raise ValueError(
                f"CameraBEVEncoder: images must be [B, N, 3, H, W], got {images.shape}"
            )
        batch_size, cameras, _, height, width = images.shape
        features = self.backbone(images.reshape(batch_size * cameras, 3, height, width))
        features = features.reshape(batch_size, cameras, *features.shape[1:])
        sampled, _ = self.view_transform(features, batch, (height, width))
        bev = self.bev_net(sampled)
        if tuple(bev.shape[-2:]) != self.bev_shape:
            raise ValueError(
                f"CameraBEVEncoder: BEV {tuple(bev.shape[-2:])}, built for {self.bev_shape}"
            )
        return bev + self.position
