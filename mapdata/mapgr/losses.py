"""MapGR losses: per decoder layer focal classification, ordered L1 points and edge direction
against the matched GT's best ordering; per GRL layer BCE of the predicted map vs the mask.

Detection losses are normalized by the number of GT instances in the batch. On the GRL layers
the detection loss is weighted by `grl_layer_detection_weight` (MapGR: 0.1-0.2) and the global
loss by `weight_global`; the other layers weigh 1. All layers are matched and scored in one
batched pass (the layers' outputs stacked), not layer by layer.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F

from mapdata.mapgr.config import LossConfig
from mapdata.mapgr.matcher import Matches, hungarian_match
from mapdata.mapgr.model import MapGROutput


def match_layers(
    logits: torch.Tensor, points: torch.Tensor, batch: Mapping[str, Any], config: LossConfig
) -> Matches:
    """Hungarian matching of stacked layer outputs: logits [L, B, Q, C], points [L, B, Q, P, 2]."""
    return hungarian_match(
        logits,
        points,
        batch["classes"],
        batch["orderings"][..., :2],
        batch["ordering_valid"],
        batch["instance_valid"],
        config.cost_class,
        config.cost_points,
        config.focal_alpha,
        config.focal_gamma,
    )


def sigmoid_focal_loss(
    logits: torch.Tensor, targets: torch.Tensor, alpha: float, gamma: float
) -> torch.Tensor:
    """Elementwise sigmoid focal loss (RetinaNet)."""
    prob = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = prob * targets + (1 - prob) * (1 - targets)
    alpha_t = alpha * targets + (1 - alpha) * (1 - targets)
    return alpha_t * (1 - p_t).pow(gamma) * ce


def detection_losses(
    logits: torch.Tensor,
    points: torch.Tensor,
    batch: Mapping[str, Any],
    matches: Matches,
    config: LossConfig,
    metres_per_unit: tuple[float, float],
) -> dict[str, torch.Tensor]:
    """Unweighted class / points / direction losses of each layer ([L] each, / number of GT);
    logits [L, B, Q, C], points [L, B, Q, P, 2] as `match_layers`."""
    num_gt = max(int(batch["instance_valid"].sum()), 1)
    gt_class = batch["classes"][matches.sample, matches.instance]
    targets = torch.zeros(logits.shape, device=logits.device)  # float32, also under autocast
    targets[matches.layer, matches.sample, matches.query, gt_class] = 1.0
    loss_class = sigmoid_focal_loss(
        logits.float(), targets, config.focal_alpha, config.focal_gamma
    ).sum(dim=(1, 2, 3))
    pred = points[matches.layer, matches.sample, matches.query].float()  # [M, P, 2]
    gt = batch["orderings"][matches.sample, matches.instance, matches.ordering, :, :2].float()
    # Mean over a line's points and coordinates, summed over the lines of each layer.
    per_line_points = (pred - gt).abs().mean(dim=(1, 2))
    scale = pred.new_tensor(metres_per_unit)  # compare directions in metres, not ROI units
    pred_edges = (pred[:, 1:] - pred[:, :-1]) * scale
    gt_edges = (gt[:, 1:] - gt[:, :-1]) * scale
    cosine = F.cosine_similarity(pred_edges, gt_edges, dim=-1, eps=1e-8)
    per_line_direction = (1 - cosine).mean(dim=1)
    return {
        "class": loss_class / num_gt,
        "points": _sum_per_layer(per_line_points, matches.per_layer) / num_gt,
        "direction": _sum_per_layer(per_line_direction, matches.per_layer) / num_gt,
    }


def _sum_per_layer(values: torch.Tensor, per_layer: tuple[int, ...]) -> torch.Tensor:
    """Sums of consecutive runs of `values` (the pairs of layer 0, then layer 1, ...)."""
    return torch.stack([chunk.sum() for chunk in values.split(list(per_layer))])


def global_loss(map_logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """BCE of the GRL map logits [B, C, H, W] against the cached mask."""
    return F.binary_cross_entropy_with_logits(map_logits.float(), mask.float())


def mapgr_loss(
    output: MapGROutput,
    batch: Mapping[str, Any],
    config: LossConfig,
    metres_per_unit: tuple[float, float],
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total weighted loss and its named parts (floats, for logging)."""
    logits = torch.stack(output.class_logits)
    points = torch.stack(output.points)
    matches = match_layers(logits, points, batch, config)
    losses = detection_losses(logits, points, batch, matches, config, metres_per_unit)
    detection = (
        config.weight_class * losses["class"]
        + config.weight_points * losses["points"]
        + config.weight_direction * losses["direction"]
    )
    num_layers, num_global = logits.shape[0], len(output.map_logits)
    weights = [config.grl_layer_detection_weight] * num_global + [1.0] * (num_layers - num_global)
    total = (detection * detection.new_tensor(weights)).sum()
    globals_ = [global_loss(map_logits, batch["mask"]) for map_logits in output.map_logits]
    for loss in globals_:
        total = total + config.weight_global * loss
    parts: dict[str, float] = {}
    values = {name: value.detach().cpu().tolist() for name, value in losses.items()}
    for layer in range(num_layers):
        for name, per_layer in values.items():
            parts[f"d{layer}.{name}"] = per_layer[layer]
    for layer, loss in enumerate(globals_):
        parts[f"d{layer}.global"] = float(loss.detach())
    parts["total"] = float(total.detach())
    return total, parts
