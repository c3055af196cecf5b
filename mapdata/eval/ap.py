"""Pooled VOC-area average precision and the evaluation result (docs/design.md, "Predictions file").

The VOC area is the rule of both shipped protocols (MapTR's `mean_ap.average_precision` and
StreamMapNet's `AP.average_precision`, mode 'area', compute it the same way).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mapdata.eval.protocol import MAPTR_SCORING, Scoring

# The two threshold sets of the MapTR-family papers, in metres (the maptr protocol's).
MAP1_THRESHOLDS: tuple[float, ...] = MAPTR_SCORING.mean_aps["mAP_1"]
MAP2_THRESHOLDS: tuple[float, ...] = MAPTR_SCORING.mean_aps["mAP_2"]
DEFAULT_THRESHOLDS: tuple[float, ...] = MAPTR_SCORING.ap_thresholds


def threshold_key(threshold: float) -> str:
    """The JSON key of a threshold: '0.5', '1.0' (Python's shortest float repr)."""
    return repr(float(threshold))


def average_precision(ranked_true_positive: np.ndarray, num_gt: int) -> float:
    """VOC area AP of a ranking (TP flags, best score first) against num_gt GT instances.

    Recall 0 is prepended with precision 0, recall 1 appended with precision 0, precision is
    made monotone from the right and summed over the recall steps. No GT gives 0.0 (as the
    baseline's eps-guarded division does).
    """
    if num_gt == 0:
        return 0.0
    tp = np.cumsum(ranked_true_positive, dtype=np.float64)
    ranks = np.arange(1, len(tp) + 1, dtype=np.float64)
    recall = np.concatenate(([0.0], tp / num_gt, [1.0]))
    precision = np.concatenate(([0.0], tp / ranks, [0.0]))
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    step = np.flatnonzero(recall[1:] != recall[:-1])
    return float(np.sum((recall[step + 1] - recall[step]) * precision[step + 1]))


def mean_ap(ap: dict[str, dict[float, float]], thresholds: tuple[float, ...]) -> float:
    """Mean over classes of the mean over thresholds."""
    return float(
        np.mean([np.mean([per_class[t] for t in thresholds]) for per_class in ap.values()])
    )


@dataclass(frozen=True)
class EvalResult:
    """AP per class name per threshold (metres, float keys), the protocol's mean APs by name
    (MapTR: mAP_1, mAP_2; StreamMapNet: mAP), counts for the report, the dimensions the
    distances were measured in (2: x, y; 3: x, y, z) and the scoring applied."""

    ap: dict[str, dict[float, float]]
    mean_aps: dict[str, float]
    num_samples: int
    num_gt: dict[str, int]
    num_pred: dict[str, int]
    scoring: Scoring
    dims: int = 2

    @property
    def mAP_1(self) -> float:
        """MapTR's mAP over 0.2 / 0.5 / 1.0 m (KeyError under another protocol)."""
        return self.mean_aps["mAP_1"]

    @property
    def mAP_2(self) -> float:
        """MapTR's mAP over 0.5 / 1.0 / 1.5 m, the papers' main number."""
        return self.mean_aps["mAP_2"]

    def to_json_dict(self) -> dict[str, Any]:
        """The `evaluate_map --json` document (docs/design.md, "Predictions file"), with the
        protocol applied."""
        return {
            "ap": {
                name: {threshold_key(t): value for t, value in per_threshold.items()}
                for name, per_threshold in self.ap.items()
            },
            **self.mean_aps,
            "num_samples": self.num_samples,
            "dims": self.dims,
            "protocol": self.scoring.to_json_dict(),
        }

    def summary(self) -> str:
        """'mAP_1 0.5500, mAP_2 0.7300': the mean APs for a one-line report."""
        return ", ".join(f"{name} {value:.4f}" for name, value in self.mean_aps.items())

    def table(self) -> str:
        """A fixed-width text table: one row per class, one column per threshold."""
        keys = list(next(iter(self.ap.values())).keys())
        header = f"{'class':<14}{'GT':>8}{'pred':>9}" + "".join(
            f"{'AP@' + threshold_key(k):>9}" for k in keys
        )
        lines = [header, "-" * len(header)]
        for name, per_threshold in self.ap.items():
            cells = "".join(f"{per_threshold[k]:>9.4f}" for k in keys)
            lines.append(f"{name:<14}{self.num_gt[name]:>8}{self.num_pred[name]:>9}{cells}")
        lines.append("-" * len(header))
        for name, value in self.mean_aps.items():
            over = "/".join(threshold_key(t) for t in self.scoring.mean_aps[name])
            lines.append(f"{name} ({over} m): {value:.4f}")
        lines.append(f"samples: {self.num_samples}")
        lines.append(f"scored in {self.dims}D ({', '.join('xyz'[: self.dims])})")
        used = self.scoring
        lines.append(
            f"protocol: {used.protocol} v{used.version} ({used.num_points} points per line)"
        )
        return "\n".join(lines)
