"""Global Representation Guidance (MapGR): the predicted map guides every query.

The predicted map (probabilities, pooled to a small grid) is flattened and embedded by an MLP
into one global vector per sample; it is concatenated to every point query and an MLP fuses the
two into the query the next decoder layer reads (added to the query as a residual, so the
decoder's own path keeps its full gradient). The query copy entering the fusion is
gradient-weakened like GRL's input.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mapdata.mapgr.grl import weaken_gradient


class GlobalRepresentationGuidance(nn.Module):
    """(queries [B, Q, P, D], map logits [B, C, H, W]) -> fused queries [B, Q, P, D]."""

    def __init__(
        self,
        embed_dims: int,
        map_channels: int,
        pool_size: tuple[int, int] = (25, 13),
        global_dims: int = 256,
        grad_weakening: float = 0.8,
    ) -> None:
        super().__init__()
        self.pool_size = tuple(pool_size)
        self.grad_weakening = grad_weakening
        flat = map_channels * self.pool_size[0] * self.pool_size[1]
        self.embed_map = nn.Sequential(
            nn.Linear(flat, global_dims), nn.ReLU(), nn.Linear(global_dims, global_dims)
        )
        self.fuse = nn.Sequential(
            nn.Linear(embed_dims + global_dims, embed_dims),
            nn.ReLU(),
            nn.Linear(embed_dims, embed_dims),
        )
        self.norm = nn.LayerNorm(embed_dims)

    def forward(self, query: torch.Tensor, map_logits: torch.Tensor) -> torch.Tensor:
        pooled = F.adaptive_avg_pool2d(torch.sigmoid(map_logits), self.pool_size)
        embedding = self.embed_map(pooled.flatten(1))  # [B, G]
        weak = weaken_gradient(query, self.grad_weakening)
        expanded = embedding[:, None, None, :].expand(*query.shape[:3], embedding.shape[-1])
        fused = self.fuse(torch.cat([weak, expanded], dim=-1))
        return self.norm(query + fused)
