"""mapdata predictions as the result JSON a MapTR-family test script writes.

The inverse of `maptr_results.import_maptr_results`: `{"meta": ..., "results": [{"sample_token",
"vectors": [{"pts", "pts_num", "cls_name", "type", "confidence_level"}]}]}`, points in MapTR's
axes (docs/maptr.md, "Axes"), 2D, tokens as the baseline's converters write them (nuScenes: the
sample token; AV2: `"{log_id}_{timestamp_ns}"`). It gives a MapTR-format file where no MapTR
model ran (the demo's round trip, tests) and shows the format by example.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mapdata.compat.maptr import maptr_layout
from mapdata.eval.evaluator import PredFrame
from mapdata.types import ALL_CLASS_NAMES, GTConfig

# The `meta` block of a camera-only MapTR config's results file.
CAMERA_META = {
    "use_lidar": False,
    "use_camera": True,
    "use_radar": False,
    "use_map": False,
    "use_external": True,
}


def maptr_token(dataset: str, sample_id: str) -> str:
    """MapTR's sample token of a cache sample id (AV2: `log/ts` -> `log_ts`)."""
    return sample_id.replace("/", "_") if dataset == "av2" else sample_id


def maptr_results_document(
    predictions: Mapping[str, PredFrame], dataset: str, config: GTConfig
) -> dict[str, Any]:
    """The result JSON (as a dict) of `predictions` on a cache of `dataset` made with `config`."""
    layout = maptr_layout(dataset, config)
    results = []
    for sample_id, (classes, scores, polylines) in predictions.items():
        vectors = []
        for class_id, score, line in zip(
            np.asarray(classes).tolist(), np.asarray(scores).tolist(), polylines, strict=True
        ):
            points = layout.from_gt_frame(np.asarray(line, dtype=np.float64)[:, :2])
            vectors.append(
                {
                    "pts": points.tolist(),
                    "pts_num": len(points),
                    "cls_name": ALL_CLASS_NAMES[int(class_id)],
                    "type": int(class_id),
                    "confidence_level": float(score),
                }
            )
        results.append({"sample_token": maptr_token(layout.dataset, sample_id), "vectors": vectors})
    return {"meta": dict(CAMERA_META), "results": results}


def write_maptr_results(
    path: str | Path, predictions: Mapping[str, PredFrame], dataset: str, config: GTConfig
) -> Path:
    """Write `maptr_results_document` as JSON atomically (temporary name, then rename)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(maptr_results_document(predictions, dataset, config)))
    os.replace(tmp, out)
    return out
