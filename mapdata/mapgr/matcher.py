"""Hungarian matching of predicted instances to GT, all decoder layers of a batch at once.

Cost = focal class cost + min over the permutation-equivalent orderings of the L1 point cost
(summed over points and coordinates, on normalized points, as MapTR's OrderedPtsL1Cost).
Padded orderings never win the min. The cost of every (layer, sample) is computed in one
batched pass; scipy's `linear_sum_assignment` then runs once per layer and sample on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

# Cost given to padded orderings so that they never win a min.
_INVALID_COST = 1e8


@dataclass(frozen=True)
class Matches:
    """Matched pairs of all layers and samples, flat (sorted by layer, then sample).

    Pair k: layer `layer[k]`, sample `sample[k]`, query `query[k]` <-> GT instance
    `instance[k]` (an index into the batch's padded instance axis) in ordering `ordering[k]`.
    """

    layer: torch.Tensor  # int64 [M]
    sample: torch.Tensor
    query: torch.Tensor
    instance: torch.Tensor
    ordering: torch.Tensor
    per_layer: tuple[int, ...]  # number of pairs of each layer

    def of(self, layer: int, sample: int) -> torch.Tensor:
        """Matched query indices of one layer and sample (ascending)."""
        keep = (self.layer == layer) & (self.sample == sample)
        return self.query[keep]


def focal_class_cost(
    logits: torch.Tensor, gt_classes: torch.Tensor, alpha: float, gamma: float
) -> torch.Tensor:
    """logits [..., B, Q, C], gt_classes [B, N] (>= 0) -> cost [..., B, Q, N] (Deformable
    DETR's focal cost)."""
    prob = logits.sigmoid()
    neg = (1 - alpha) * prob.pow(gamma) * -(1 - prob + 1e-8).log()
    pos = alpha * (1 - prob).pow(gamma) * -(prob + 1e-8).log()
    index = gt_classes[:, None, :].expand(*logits.shape[:-1], gt_classes.shape[-1])
    return (pos - neg).gather(-1, index)


def ordering_l1(points: torch.Tensor, orderings: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Summed L1 between points [B, M, P, D] and every ordering [B, N, O, P, D] -> [B, M, N, O].

    Invalid orderings (valid [B, N, O] False) cost _INVALID_COST.
    """
    batch, num_gt, num_orderings = orderings.shape[:3]
    flat_gt = orderings.reshape(batch, num_gt * num_orderings, -1)
    flat_points = points.reshape(batch, points.shape[1], -1)
    cost = torch.cdist(flat_points, flat_gt, p=1).view(batch, -1, num_gt, num_orderings)
    return cost.masked_fill(~valid[:, None], _INVALID_COST)


@torch.no_grad()
def match_costs(
    logits: torch.Tensor,
    points: torch.Tensor,
    gt_classes: torch.Tensor,
    gt_orderings: torch.Tensor,
    gt_ordering_valid: torch.Tensor,
    cost_class: float,
    cost_points: float,
    alpha: float = 0.25,
    gamma: float = 2.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Matching cost [L, B, Q, N] and the best ordering of each pair [L, B, Q, N].

    logits [L, B, Q, C], points [L, B, Q, P, D]; GT padded: classes [B, N] (-1 padding),
    orderings [B, N, O, P, D], ordering_valid [B, N, O].
    """
    layers, batch, queries = logits.shape[:3]
    flat_points = points.float().transpose(0, 1).reshape(batch, layers * queries, *points.shape[3:])
    point_cost = ordering_l1(flat_points, gt_orderings.float(), gt_ordering_valid)
    point_cost, best = point_cost.min(-1)  # [B, L*Q, N]
    point_cost = point_cost.view(batch, layers, queries, -1).transpose(0, 1)
    best = best.view(batch, layers, queries, -1).transpose(0, 1)
    class_cost = focal_class_cost(logits.float(), gt_classes.clamp_min(0), alpha, gamma)
    return cost_class * class_cost + cost_points * point_cost, best


@torch.no_grad()
def hungarian_match(
    logits: torch.Tensor,
    points: torch.Tensor,
    gt_classes: torch.Tensor,
    gt_orderings: torch.Tensor,
    gt_ordering_valid: torch.Tensor,
    instance_valid: torch.Tensor,
    cost_class: float,
    cost_points: float,
    alpha: float = 0.25,
    gamma: float = 2.0,
) -> Matches:
    """Match every layer and sample (shapes as `match_costs`; instance_valid [B, N])."""
    device = logits.device
    cost, best = match_costs(
        logits,
        points,
        gt_classes,
        gt_orderings,
        gt_ordering_valid,
        cost_class,
        cost_points,
        alpha,
        gamma,
    )
    cost_np = cost.cpu().numpy().astype(np.float64)
    best_np = best.cpu().numpy()
    valid_np = instance_valid.cpu().numpy()
    columns = [np.flatnonzero(valid_np[b]) for b in range(valid_np.shape[0])]
    rows: list[np.ndarray] = []
    per_layer = []
    for layer in range(cost_np.shape[0]):
        count = 0
        for sample, instances in enumerate(columns):
            if instances.size == 0:
                continue
            query, column = linear_sum_assignment(cost_np[layer, sample][:, instances])
            instance = instances[column]
            ordering = best_np[layer, sample, query, instance]
            ids = np.full_like(query, layer), np.full_like(query, sample)
            rows.append(np.stack([*ids, query, instance, ordering]))
            count += query.size
        per_layer.append(count)
    flat = np.concatenate(rows, axis=1) if rows else np.zeros((5, 0), dtype=np.int64)
    layer_t, sample_t, query_t, instance_t, ordering_t = torch.as_tensor(
        flat.astype(np.int64), device=device
    )
    return Matches(layer_t, sample_t, query_t, instance_t, ordering_t, tuple(per_layer))
