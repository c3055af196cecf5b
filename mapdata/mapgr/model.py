"""MapGR: a BEV encoder, the MapTR-style decoder, and GRL + GRG after the first layers.

Layer l reads the queries, refines the reference points with its point head (MapTR's iterative
refinement: the next layer starts from this layer's detached prediction) and, for
l < global_layers, GRL predicts the map from its queries and GRG fuses that map into the queries
the next layer reads.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from mapdata.mapgr.bev import BEVEncoder, RasterBEVEncoder
from mapdata.mapgr.camera_bev import CameraBEVEncoder
from mapdata.mapgr.config import ModelConfig
from mapdata.mapgr.decoder import DecoderLayer, DetectionHeads
from mapdata.mapgr.grg import GlobalRepresentationGuidance
from mapdata.mapgr.grl import GlobalRepresentationLearning


@dataclass
class MapGROutput:
    """Per decoder layer: class logits [B, Q, C], points [B, Q, P, 2] (normalized), the
    layer's output queries [B, Q, P, D]; per GRL layer: map logits [B, C, H, W]."""

    class_logits: list[torch.Tensor]
    points: list[torch.Tensor]
    queries: list[torch.Tensor]
    map_logits: list[torch.Tensor]


class MapGR(nn.Module):
    """The whole model; `encoder` is any `BEVEncoder` giving config.embed_dims channels.

    GRL predicts (and GRG reads) a map of `mask_channels` channels, those of the cached mask
    it is supervised with: one per class, or 1 for a `--merged-mask` cache.
    """

    def __init__(
        self,
        config: ModelConfig,
        encoder: BEVEncoder,
        mask_shape: tuple[int, int],
        mask_channels: int | None = None,
    ) -> None:
        super().__init__()
        map_channels = config.num_classes if mask_channels is None else mask_channels
        if encoder.embed_dims != config.embed_dims:
            raise ValueError(
                f"MapGR: encoder gives {encoder.embed_dims} channels, "
                f"the decoder expects {config.embed_dims}"
            )
        self.config = config
        self.encoder = encoder
        dims = config.embed_dims
        self.instance_embedding = nn.Embedding(config.num_queries, 2 * dims)
        self.point_embedding = nn.Embedding(config.num_points, 2 * dims)
        self.initial_reference = nn.Linear(dims, 2)
        self.layers = nn.ModuleList(
            DecoderLayer(
                dims, config.num_heads, config.ffn_dims, config.num_sampling_points, config.dropout
            )
            for _ in range(config.num_layers)
        )
        self.heads = nn.ModuleList(
            DetectionHeads(dims, config.num_classes) for _ in range(config.num_layers)
        )
        global_layers = config.uses_global_layers
        self.grl = nn.ModuleList(
            GlobalRepresentationLearning(
                dims,
                config.num_queries,
                map_channels,
                mask_shape,
                map_size=config.grl_map_size,
                hidden_dims=config.grl_hidden,
                cnn_channels=config.grl_cnn_channels,
                grad_weakening=config.grad_weakening,
            )
            for _ in range(global_layers)
        )
        self.grg = nn.ModuleList(
            GlobalRepresentationGuidance(
                dims,
                map_channels,
                pool_size=config.grg_pool_size,
                global_dims=config.grg_embed_dims,
                grad_weakening=config.grad_weakening,
            )
            for _ in range(global_layers if config.grg else 0)
        )

    def forward(self, batch: Mapping[str, Any]) -> MapGROutput:
        bev = self.encoder(batch)
        batch_size = bev.shape[0]
        dims = self.config.embed_dims
        # Hierarchical queries: instance + point embeddings, split into (position, content).
        embedding = self.instance_embedding.weight[:, None, :] + self.point_embedding.weight[None]
        query_pos, query = embedding.split(dims, dim=-1)
        query_pos = query_pos.expand(batch_size, -1, -1, -1)
        query = query.expand(batch_size, -1, -1, -1)
        reference = torch.sigmoid(self.initial_reference(query_pos))
        out = MapGROutput([], [], [], [])
        for index, (layer, heads) in enumerate(zip(self.layers, self.heads, strict=True)):
            query = layer(query, query_pos, reference, bev)
            logits, points = heads(query, reference)
            out.class_logits.append(logits)
            out.points.append(points)
            out.queries.append(query)
            reference = points.detach()
            # GRL is supervision only, unless GRG reads its map: skipped at inference then.
            if index < len(self.grl) and (self.training or index < len(self.grg)):
                map_logits = self.grl[index](query)
                out.map_logits.append(map_logits)
                if index < len(self.grg):
                    query = self.grg[index](query, map_logits)
        return out


def build_model(
    config: ModelConfig,
    mask_shape: tuple[int, int],
    in_channels: int,
    roi: tuple[float, float, float, float] | None = None,
) -> MapGR:
    """MapGR over the encoder `config.input` names: the raster one (degraded cached mask of
    `in_channels`) or the camera one (needs the cache's `roi`); GRL predicts `in_channels`."""
    encoder: BEVEncoder
    if config.input == "cameras":
        if roi is None:
            raise ValueError("build_model: the camera encoder needs the cache's ROI")
        encoder = CameraBEVEncoder(
            roi,
            mask_shape,
            config.embed_dims,
            bev_stride=config.bev_stride,
            ipm_stride=config.ipm_stride,
            image_channels=config.image_channels,
            image_blocks=config.image_blocks,
            image_stem_stride=config.image_stem_stride,
            feature_channels=config.image_feature_channels,
            hidden_channels=config.encoder_channels,
        )
    else:
        encoder = RasterBEVEncoder(
            in_channels,
            mask_shape,
            config.embed_dims,
            stride=config.bev_stride,
            hidden_channels=config.encoder_channels,
        )
    return MapGR(config, encoder, mask_shape, mask_channels=in_channels)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
