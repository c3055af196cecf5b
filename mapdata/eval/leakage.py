"""AP of leaking and non-leaking validation samples separately (`evaluate_map --by-leakage`).

A sample leaks when its distance to the nearest training sample of the split set, the cache's
`nearest_train_m` (cache format 3, `prepare_* --nearest-train`; docs/splits.md), is below
the leak distance (default 5 m, Lilja et al.'s figure); +inf (a city without training
samples) never leaks. Each part is evaluated on its own, exactly as `evaluate` would score a
GT of only those samples and their predictions: the two parts' APs are not parts of the
whole's AP (AP is not additive), so the whole is reported beside them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from mapdata.errors import InputError
from mapdata.eval.ap import EvalResult
from mapdata.eval.evaluator import GTFrame, PredFrame

DEFAULT_LEAK_DISTANCE_M = 5.0
PARTS = ("leaking", "non_leaking")


@dataclass(frozen=True)
class LeakageParts:
    """Sample ids of the selected GT frames below and at or beyond the leak distance."""

    leaking: tuple[str, ...]
    non_leaking: tuple[str, ...]


def split_by_leakage(
    distances: Mapping[str, float | None], leak_distance_m: float, source: str
) -> LeakageParts:
    """Sort sample ids by `nearest_train_m < leak_distance_m`; InputError naming the first
    sample without a value, with the way to record it."""
    missing = [sid for sid, value in distances.items() if value is None]
    if missing:
        raise InputError(
            source,
            missing[0],
            f"{len(missing)} of {len(distances)} selected samples have no nearest_train_m "
            "(a cache older than format 3, or prepared without it): rebuild the cache with "
            "prepare_* --nearest-train for --by-leakage",
        )
    leaking = tuple(sid for sid, value in distances.items() if value < leak_distance_m)
    non_leaking = tuple(sid for sid, value in distances.items() if value >= leak_distance_m)
    return LeakageParts(leaking, non_leaking)


def evaluate_parts(
    gt: Mapping[str, GTFrame],
    pred: Mapping[str, PredFrame],
    parts: LeakageParts,
    leak_distance_m: float,
    evaluate_part: Callable[[dict[str, GTFrame], dict[str, PredFrame]], EvalResult],
) -> dict[str, Any]:
    """The `"by_leakage"` JSON record: each part's result (its `to_json_dict` without the
    protocol, recorded once at the top; null for a part without samples), the leak
    distance and the samples per part. `evaluate_part(gt, pred)` scores one part."""
    record: dict[str, Any] = {}
    for name in PARTS:
        ids = getattr(parts, name)
        if not ids:
            record[name] = None
            continue
        part_gt = {sid: gt[sid] for sid in ids}
        part_pred = {sid: pred[sid] for sid in ids if sid in pred}
        result = evaluate_part(part_gt, part_pred).to_json_dict()
        result.pop("protocol")
        record[name] = result
    record["leak_distance_m"] = leak_distance_m
    record["num_samples"] = {name: len(getattr(parts, name)) for name in PARTS}
    return record
