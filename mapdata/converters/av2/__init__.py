"""Argoverse 2: frames, map records, the batched GT rules, the converter (in `converter`,
which defines `CONVERTER`) and the dataset's profile (`profile`).

The names below load on first use, so importing `mapdata.converters.av2.profile` does not
import the converter or the devkit.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"CONVERTER", "Av2Converter", "Av2LogTask"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module("mapdata.converters.av2.converter"), name)
    raise AttributeError(f"module 'mapdata.converters.av2' has no attribute {name!r}")


__all__ = sorted(_LAZY)
