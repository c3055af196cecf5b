"""Model and loss settings of the MapGR trainer, one frozen dataclass each.

Defaults follow the MapTR/MapGR papers at their size (256-d queries, 50 instance queries,
6 decoder layers, GRL/GRG after the first 2 layers, gradient weakening c = 0.8); tests and the
ablation script shrink the dimensions.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

# What the BEV encoder reads: the camera images, or a copy of the cached mask (the control).
INPUTS = ("cameras", "mask")


@dataclass(frozen=True)
class ModelConfig:
    """Shape of the BEV encoder, the decoder and the GRL/GRG modules."""

    num_classes: int = 3
    num_points: int = 20
    point_dims: int = 2
    embed_dims: int = 256
    num_queries: int = 50
    num_layers: int = 6
    num_heads: int = 8
    ffn_dims: int = 512
    num_sampling_points: int = 4
    dropout: float = 0.1
    bev_stride: int = 4
    encoder_channels: int = 64
    grl: bool = True
    grg: bool = True
    global_layers: int = 2
    grl_hidden: int = 2048
    grl_map_size: tuple[int, int] = (50, 25)
    grl_cnn_channels: int = 64
    grg_pool_size: tuple[int, int] = (25, 13)
    grg_embed_dims: int = 256
    grad_weakening: float = 0.8
    # The BEV encoder's input: "mask" (a copy of the cached GT mask, the cheap control) or
    # "cameras" (the images through `CameraBEVEncoder`); the image backbone's stages (one
    # stride-2 stage per entry), residual blocks per stage, the stride of its stem (1: none),
    # output channels, and the stride of the ground-plane sampling grid relative to the mask.
    input: str = "mask"
    image_channels: tuple[int, ...] = (128, 256, 512)
    image_blocks: int = 2
    image_stem_stride: int = 4
    image_feature_channels: int = 256
    ipm_stride: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "grl_map_size", tuple(self.grl_map_size))
        object.__setattr__(self, "grg_pool_size", tuple(self.grg_pool_size))
        object.__setattr__(self, "image_channels", tuple(self.image_channels))
        if self.input not in INPUTS:
            raise ValueError(f"ModelConfig.input must be one of {INPUTS}, got {self.input!r}")
        if not self.image_channels or min(self.image_channels) < 1 or self.image_blocks < 0:
            raise ValueError("ModelConfig: image_channels must be >= 1 each, image_blocks >= 0")
        if self.image_stem_stride not in (1, 2, 4, 8):
            raise ValueError("ModelConfig.image_stem_stride must be 1, 2, 4 or 8")
        if self.image_feature_channels < 1 or self.ipm_stride not in (1, 2, 4, 8):
            raise ValueError("ModelConfig: image_feature_channels >= 1, ipm_stride 1, 2, 4 or 8")
        if self.input == "cameras" and self.bev_stride % self.ipm_stride:
            raise ValueError(
                f"ModelConfig.ipm_stride {self.ipm_stride} must divide bev_stride {self.bev_stride}"
            )
        positive = (
            "num_classes",
            "num_points",
            "embed_dims",
            "num_queries",
            "num_layers",
            "num_heads",
            "ffn_dims",
            "num_sampling_points",
            "encoder_channels",
            "grl_hidden",
            "grl_cnn_channels",
            "grg_embed_dims",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"ModelConfig.{name} must be >= 1, got {getattr(self, name)}")
        if min(*self.grl_map_size, *self.grg_pool_size) < 1:
            raise ValueError("ModelConfig: grl_map_size and grg_pool_size must be >= 1")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"ModelConfig.dropout must be in [0, 1), got {self.dropout}")
        if self.grg and not self.grl:
            raise ValueError("ModelConfig: grg needs grl (GRG reads the map GRL predicts)")
        if not 0 <= self.global_layers < self.num_layers:
            raise ValueError(
                f"ModelConfig.global_layers must be in [0, num_layers), got {self.global_layers}"
            )
        if self.embed_dims % self.num_heads:
            raise ValueError(
                f"ModelConfig.embed_dims={self.embed_dims} must divide into "
                f"num_heads={self.num_heads}"
            )
        if not 0.0 <= self.grad_weakening <= 1.0:
            raise ValueError(
                f"ModelConfig.grad_weakening must be in [0, 1], got {self.grad_weakening}"
            )
        if self.point_dims != 2:
            raise ValueError("ModelConfig.point_dims: only 2D points are supported")

    @property
    def uses_global_layers(self) -> int:
        """How many leading layers carry GRL (0 for the baseline)."""
        return self.global_layers if self.grl else 0

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["grl_map_size"] = list(self.grl_map_size)
        data["grg_pool_size"] = list(self.grg_pool_size)
        data["image_channels"] = list(self.image_channels)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        return cls(**_known(cls, data))


@dataclass(frozen=True)
class LossConfig:
    """Matching costs and loss weights (MapTR's values; GRL-layer weights from MapGR)."""

    cost_class: float = 2.0
    cost_points: float = 5.0
    weight_class: float = 2.0
    weight_points: float = 5.0
    weight_direction: float = 0.005
    weight_global: float = 1.0
    grl_layer_detection_weight: float = 0.2
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LossConfig:
        return cls(**_known(cls, data))


def _known(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    known = [f.name for f in fields(cls)]
    unknown = sorted(k for k in data if k not in known)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {unknown}")
    return dict(data)
