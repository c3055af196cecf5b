"""nuScenes: tables, map expansion, the per-map index of the GT rules, the converter (in
`converter`, which defines `CONVERTER`) and the dataset's profile (`profile`).

The names below load on first use, so importing `mapdata.converters.nuscenes.profile` does not
import the converter or the devkit.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"CONVERTER", "NuScenesConverter", "NuScenesTask"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module("mapdata.converters.nuscenes.converter"), name)
    raise AttributeError(f"module 'mapdata.converters.nuscenes' has no attribute {name!r}")


__all__ = sorted(_LAZY)
