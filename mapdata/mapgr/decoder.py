"""MapTR-style decoder layer and per-layer heads, plain PyTorch (no custom CUDA ops).

Queries are hierarchical: query[b, i, j] = instance query i + point query j, shape
[B, Q, num_points, D]. A layer runs MapTRv2's decoupled self-attention (across instances for
each point index, then across the points of each instance), a single-scale deformable
cross-attention that samples the BEV with `grid_sample` around each query's reference point,
and a feed-forward block. Reference points are normalized GT-frame (x, y) in [0, 1].
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    x = x.clamp(eps, 1 - eps)
    return torch.log(x / (1 - x))


def reference_to_grid(reference: torch.Tensor) -> torch.Tensor:
    """Normalized (x, y) -> grid_sample (gx, gy) on a BEV laid out like the mask.

    Row 0 is x = x_max and column 0 is y = y_max, so gx = 1 - 2 y and gy = 1 - 2 x.
    """
    return torch.stack([1 - 2 * reference[..., 1], 1 - 2 * reference[..., 0]], dim=-1)


class BEVSamplingAttention(nn.Module):
    """Deformable attention on one BEV level: K learned offsets per head around each reference."""

    def __init__(self, embed_dims: int, num_heads: int, num_points: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.num_points = num_points
        self.offsets = nn.Linear(embed_dims, num_heads * num_points * 2)
        self.weights = nn.Linear(embed_dims, num_heads * num_points)
        self.value = nn.Linear(embed_dims, embed_dims)
        self.output = nn.Linear(embed_dims, embed_dims)
        nn.init.zeros_(self.offsets.weight)
        nn.init.uniform_(self.offsets.bias, -1.0, 1.0)  # a small spread of pixels to start with
        nn.init.zeros_(self.weights.weight)
        nn.init.zeros_(self.weights.bias)

    def forward(
        self, query: torch.Tensor, reference: torch.Tensor, bev: torch.Tensor
    ) -> torch.Tensor:
        """query [B, M, D], reference [B, M, 2] in [0, 1], bev [B, D, Hb, Wb] -> [B, M, D]."""
        batch, num_queries, dims = query.shape
        heads, points = self.num_heads, self.num_points
        bev_h, bev_w = bev.shape[-2:]
        value = self.value(bev.flatten(2).transpose(1, 2))  # [B, HW, D]
        value = value.transpose(1, 2).reshape(batch * heads, dims // heads, bev_h, bev_w)
        # Offsets are in BEV pixels; one pixel is 2/W (gx) and 2/H (gy) in grid units.
        pixel = query.new_tensor([2.0 / bev_w, 2.0 / bev_h])
        offsets = self.offsets(query).view(batch, num_queries, heads, points, 2) * pixel
        grid = reference_to_grid(reference)[:, :, None, None, :] + offsets
        grid = grid.permute(0, 2, 1, 3, 4).reshape(batch * heads, num_queries, points, 2)
        sampled = F.grid_sample(value, grid, mode="bilinear", align_corners=False)
        weights = self.weights(query).view(batch, num_queries, heads, points).softmax(-1)
        weights = weights.permute(0, 2, 1, 3).reshape(batch * heads, 1, num_queries, points)
        mixed = (sampled * weights).sum(-1)  # [B*heads, D/heads, M]
        mixed = mixed.view(batch, dims, num_queries).transpose(1, 2)
        return self.output(mixed)


def _dropout(p: float) -> nn.Module:
    """Dropout, or nothing at all when p = 0 (no mask drawn, the fast attention kernel)."""
    return nn.Dropout(p) if p > 0 else nn.Identity()


class DecoderLayer(nn.Module):
    """Decoupled self-attention, BEV sampling attention, FFN; post-norm as in DETR."""

    def __init__(
        self,
        embed_dims: int,
        num_heads: int,
        ffn_dims: int,
        num_sampling_points: int,
        dropout: float,
    ) -> None:
        super().__init__()
        self.inter_attention = nn.MultiheadAttention(
            embed_dims, num_heads, dropout=dropout, batch_first=True
        )
        self.intra_attention = nn.MultiheadAttention(
            embed_dims, num_heads, dropout=dropout, batch_first=True
        )
        self.cross_attention = BEVSamplingAttention(embed_dims, num_heads, num_sampling_points)
        self.ffn = nn.Sequential(
            nn.Linear(embed_dims, ffn_dims),
            nn.ReLU(),
            _dropout(dropout),
            nn.Linear(ffn_dims, embed_dims),
        )
        self.norms = nn.ModuleList(nn.LayerNorm(embed_dims) for _ in range(4))
        self.dropout = _dropout(dropout)

    def forward(
        self,
        query: torch.Tensor,
        query_pos: torch.Tensor,
        reference: torch.Tensor,
        bev: torch.Tensor,
    ) -> torch.Tensor:
        """query, query_pos [B, Q, P, D]; reference [B, Q, P, 2]; bev [B, D, Hb, Wb]."""
        batch, num_queries, num_points, dims = query.shape
        # Across instances, for each point index.
        x = query.transpose(1, 2).reshape(batch * num_points, num_queries, dims)
        pos = query_pos.transpose(1, 2).reshape(batch * num_points, num_queries, dims)
        attended = self.inter_attention(x + pos, x + pos, x, need_weights=False)[0]
        x = self.norms[0](x + self.dropout(attended))
        x = x.view(batch, num_points, num_queries, dims).transpose(1, 2)
        # Across the points of each instance.
        x = x.reshape(batch * num_queries, num_points, dims)
        pos = query_pos.reshape(batch * num_queries, num_points, dims)
        attended = self.intra_attention(x + pos, x + pos, x, need_weights=False)[0]
        x = self.norms[1](x + self.dropout(attended))
        # Into the BEV.
        x = x.view(batch, num_queries * num_points, dims)
        pos = query_pos.reshape(batch, num_queries * num_points, dims)
        flat_reference = reference.reshape(batch, num_queries * num_points, 2)
        sampled = self.cross_attention(x + pos, flat_reference, bev)
        x = self.norms[2](x + self.dropout(sampled))
        x = self.norms[3](x + self.dropout(self.ffn(x)))
        return x.view(batch, num_queries, num_points, dims)


class DetectionHeads(nn.Module):
    """One layer's class head (on the instance = mean of its point queries) and point head."""

    def __init__(self, embed_dims: int, num_classes: int) -> None:
        super().__init__()
        self.classify = nn.Sequential(
            nn.Linear(embed_dims, embed_dims),
            nn.LayerNorm(embed_dims),
            nn.ReLU(),
            nn.Linear(embed_dims, num_classes),
        )
        self.regress = nn.Sequential(
            nn.Linear(embed_dims, embed_dims),
            nn.ReLU(),
            nn.Linear(embed_dims, embed_dims),
            nn.ReLU(),
            nn.Linear(embed_dims, 2),
        )
        nn.init.constant_(self.classify[-1].bias, -4.6)  # prior probability 0.01, as in DETR
        nn.init.normal_(self.regress[-1].weight, std=0.01)  # small first steps
        nn.init.zeros_(self.regress[-1].bias)

    def forward(
        self, query: torch.Tensor, reference: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """query [B, Q, P, D], reference [B, Q, P, 2] -> logits [B, Q, C], points [B, Q, P, 2]."""
        logits = self.classify(query.mean(dim=2))
        points = torch.sigmoid(self.regress(query) + inverse_sigmoid(reference))
        return logits, points
