"""Named run presets of train_mapgr: the paper's sizes, and a small model that learns on a CPU.

A preset fills every training and model option the command line leaves out; an explicit
option always wins. `paper` is the MapTR/MapGR size (the defaults of `ModelConfig` and
`TrainConfig`); `cpu-small` is sized to show learning in minutes on two CPU cores (the demo
uses it): a 64-d decoder with 24 queries, 3 layers (GRL/GRG after the first two), no dropout
and a higher learning rate. Each preset also sizes the camera encoder (`--input cameras`):
`paper` reads the images at 1/2 of their recorded size (the paper's nuScenes x0.5) through a
ResNet-18-shaped backbone trained from scratch (a stride-4 stem, 3 stages of 128 / 256 / 512
channels with 2 residual blocks each, stride 32; the paper's ResNet-50 needs pretrained
weights, which are not downloaded);
`cpu-small` reads them at 1/4 through 3 stages of 16 / 32 / 64 channels with no residual
blocks, sampled straight onto the decoder's BEV grid (`ipm_stride` 4).
"""

from __future__ import annotations

from dataclasses import dataclass

from mapdata.mapgr.config import ModelConfig


@dataclass(frozen=True)
class Preset:
    """Training-schedule defaults and the model shape of one preset."""

    description: str
    model: ModelConfig
    steps: int
    batch_size: int
    lr: float
    warmup_steps: int
    # Camera images at this scale of their recorded size (None: as recorded / not cameras).
    image_scale: float | None = None


_CPU_SMALL = ModelConfig(
    embed_dims=64,
    num_queries=24,
    num_layers=3,
    num_heads=4,
    ffn_dims=128,
    dropout=0.0,
    encoder_channels=32,
    grl_hidden=256,
    grl_cnn_channels=32,
    grg_embed_dims=64,
    image_channels=(16, 32, 64),
    image_blocks=0,
    image_stem_stride=1,
    image_feature_channels=64,
    ipm_stride=4,
)

PRESETS: dict[str, Preset] = {
    "paper": Preset(
        description="the MapTR/MapGR paper's sizes (256-d, 50 queries, 6 layers)",
        model=ModelConfig(),
        steps=1000,
        batch_size=4,
        lr=6e-4,
        warmup_steps=50,
        image_scale=0.5,
    ),
    "cpu-small": Preset(
        description="a small model that learns in minutes on a CPU (64-d, 24 queries, 3 layers)",
        model=_CPU_SMALL,
        steps=1000,
        batch_size=4,
        lr=2e-3,
        warmup_steps=50,
        image_scale=0.25,
    ),
}
