"""Chamfer-distance AP evaluation of vectorized map predictions (docs/gt_rules.md, "Evaluation")."""

from mapdata.eval.ap import DEFAULT_THRESHOLDS, MAP1_THRESHOLDS, MAP2_THRESHOLDS, EvalResult
from mapdata.eval.evaluator import evaluate
from mapdata.eval.gt import load_gt
from mapdata.eval.predictions import read_predictions, write_predictions

__all__ = [
    "DEFAULT_THRESHOLDS",
    "MAP1_THRESHOLDS",
    "MAP2_THRESHOLDS",
    "EvalResult",
    "evaluate",
    "load_gt",
    "read_predictions",
    "write_predictions",
]
