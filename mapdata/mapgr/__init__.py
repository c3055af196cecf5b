"""Minimal MapGR trainer: MapTR-style decoder with GRL and GRG modules.

The modules are plain `torch.nn.Module`s, importable by other code bases; the trainer reads a
mapdata cache and writes predictions for `mapdata.eval` (see docs/mapgr.md). The names below
load on first use, so `mapdata.mapgr.run_config` (and `train_mapgr --help`) loads no torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "BEVEncoder": "mapdata.mapgr.bev",
    "RasterBEVEncoder": "mapdata.mapgr.bev",
    "CameraBEVEncoder": "mapdata.mapgr.camera_bev",
    "LossConfig": "mapdata.mapgr.config",
    "ModelConfig": "mapdata.mapgr.config",
    "DegradeConfig": "mapdata.mapgr.run_config",
    "degrade_masks": "mapdata.mapgr.degrade",
    "GlobalRepresentationGuidance": "mapdata.mapgr.grg",
    "GlobalRepresentationLearning": "mapdata.mapgr.grl",
    "weaken_gradient": "mapdata.mapgr.grl",
    "MapGR": "mapdata.mapgr.model",
    "MapGROutput": "mapdata.mapgr.model",
    "build_model": "mapdata.mapgr.model",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mapdata.mapgr' has no attribute {name!r}")


__all__ = sorted(_LAZY)
