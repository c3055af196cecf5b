"""Chamfer-distance AP evaluation of vectorized map predictions (docs/gt_rules.md, "Evaluation")."""

from __future__ import annotations

import importlib
from typing import Any

# name -> its module, imported on first access: `mapdata.eval.ap` alone (the thresholds of
# `evaluate_map --help`) loads no cache reader, pyarrow or evaluator.
_LAZY = {
    "DEFAULT_THRESHOLDS": "mapdata.eval.ap",
    "MAP1_THRESHOLDS": "mapdata.eval.ap",
    "MAP2_THRESHOLDS": "mapdata.eval.ap",
    "EvalResult": "mapdata.eval.ap",
    "evaluate": "mapdata.eval.evaluator",
    "load_gt": "mapdata.eval.gt",
    "read_predictions": "mapdata.eval.predictions",
    "write_predictions": "mapdata.eval.predictions",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mapdata.eval' has no attribute {name!r}")


__all__ = sorted(_LAZY)
