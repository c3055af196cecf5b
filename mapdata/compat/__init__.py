"""Adapters to the tensor layouts, GT objects and result files of other code bases (MapTR family).

`MapTRInstanceLines` lives in `mapdata.compat.maptr_lines` and is exported here (not from
`mapdata.compat.maptr`, whose module holds the tensor adapter). It loads on first use (it
needs torch), so importing `mapdata.compat.maptr_export` or `.maptr_results` loads no torch.
"""

from __future__ import annotations

import importlib
from typing import Any


def __getattr__(name: str) -> Any:
    if name == "MapTRInstanceLines":
        return importlib.import_module("mapdata.compat.maptr_lines").MapTRInstanceLines
    raise AttributeError(f"module 'mapdata.compat' has no attribute {name!r}")


__all__ = ["MapTRInstanceLines"]
