"""Global Representation Learning (MapGR): all queries together predict the rasterized map.

Per instance the mean of its point queries goes through an MLP to an h x w map; the n maps are
stacked as n channels, a light CNN turns them into C class channels, and bilinear upsampling
brings them to the mask size. The logits are supervised with BCE against the cached
multi-class mask, so every query, matched or not, gets a gradient from the global loss.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def weaken_gradient(x: torch.Tensor, c: float) -> torch.Tensor:
    """f(X) = (1 - c) X + c X.detach(): the same value, the gradient scaled by (1 - c)."""
    if c == 0.0:
        return x
    return (1.0 - c) * x + c * x.detach()


class GlobalRepresentationLearning(nn.Module):
    """Queries [B, Q, P, D] -> map logits [B, C, H, W]."""

    def __init__(
        self,
        embed_dims: int,
        num_queries: int,
        map_channels: int,
        mask_shape: tuple[int, int],
        map_size: tuple[int, int] = (50, 25),
        hidden_dims: int = 2048,
        cnn_channels: int = 64,
        grad_weakening: float = 0.8,
    ) -> None:
        super().__init__()
        self.map_size = tuple(map_size)
        self.mask_shape = tuple(mask_shape)
        self.grad_weakening = grad_weakening
        height, width = self.map_size
        self.to_map = nn.Sequential(
            nn.Linear(embed_dims, hidden_dims), nn.ReLU(), nn.Linear(hidden_dims, height * width)
        )
        self.cnn = nn.Sequential(
            nn.Conv2d(num_queries, cnn_channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(cnn_channels, cnn_channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(cnn_channels, map_channels, 1),
        )

    def forward(self, query: torch.Tensor) -> torch.Tensor:
        instances = weaken_gradient(query, self.grad_weakening).mean(dim=2)  # [B, Q, D]
        batch, num_queries, _ = instances.shape
        maps = self.to_map(instances).view(batch, num_queries, *self.map_size)
        logits = self.cnn(maps)
        return F.interpolate(logits, size=self.mask_shape, mode="bilinear", align_corners=False)
