"""Named run presets of train_mapgr: the paper's sizes, and a small model that learns on a CPU.

A preset fills every training and model option the command line leaves out; an explicit
option always wins. `paper` is the MapTR/MapGR size (the defaults of `ModelConfig` and
`TrainConfig`); `cpu-small` is sized to show learning in minutes on two CPU cores (the demo
uses it): a 64-d decoder with 24 queries, 3 layers (GRL/GRG after the first two), no dropout
and a higher learning rate.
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


PRESETS: dict[str, Preset] = {
    "paper": Preset(
        description="the MapTR/MapGR paper's sizes (256-d, 50 queries, 6 layers)",
        model=ModelConfig(),
        steps=1000,
        batch_size=4,
        lr=6e-4,
        warmup_steps=50,
    ),
    "cpu-small": Preset(
        description="a small model that learns in minutes on a CPU (64-d, 24 queries, 3 layers)",
        model=ModelConfig(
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
        ),
        steps=1000,
        batch_size=4,
        lr=2e-3,
        warmup_steps=50,
    ),
}
