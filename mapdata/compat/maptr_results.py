"""A MapTR-family result JSON as mapdata's predictions (docs/design.md, "Predictions file").

The baseline's `_format_bbox` writes `{"meta": ..., "results": [{"sample_token": str,
"vectors": [{"pts": [[x, y(, z)], ...], "pts_num": int, "cls_name": str, "type": int,
"confidence_level": float}, ...]}, ...]}`, points in metres in MapTR's axes. This module maps
each record to a sample id of a GT cache (nuScenes: the sample token itself; AV2: the token
`"{log_id}_{timestamp_ns}"` the baseline's converter builds, to `"{log_id}/{timestamp_ns}"`),
each class to our id (by `cls_name` when present, else `type`; a class the GT cache's config
lacks, such as MapTRv2's centerline against a three-class cache, is an error or skipped and
counted), and the points to the cache's
GT frame (nuScenes (x right, y forward) -> (x forward, y left); AV2 unchanged), keeping z
where the file has it: a file of [x, y, z] points (the baseline's AV2 code_size 3) imports as
3D predictions, one of [x, y] points as 2D; a file mixing both is refused. Values must be
finite in float32, the predictions file's type (1e39 would become inf).
Anything else is an InputError naming the file, the record and the problem.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mapdata.cache.reader import MapCache
from mapdata.converters.registry import dataset_names, get_profile
from mapdata.errors import InputError
from mapdata.eval.evaluator import PredFrame
from mapdata.types import ALL_CLASS_NAMES


@dataclass(frozen=True)
class ImportedResults:
    """Predictions by sample id (in the results file's order), and what was left out.

    `skipped_by_class` counts predictions of classes the cache does not hold (e.g. MapTRv2's
    centerline against a three-class cache), only when the import was asked to skip them;
    `gt_without_result` counts GT samples no record mentions (the baseline evaluates AV2 on
    every 4th frame, for one).
    """

    predictions: dict[str, PredFrame]
    dataset: str
    skipped_by_class: dict[str, int] = field(default_factory=dict)
    gt_without_result: int = 0
    dims: int = 2  # 3 when the file's points have z (polylines [K, 3]), else 2

    @property
    def num_predictions(self) -> int:
        return sum(len(classes) for classes, _, _ in self.predictions.values())


def gt_frame_from_maptr(dataset: str, points: np.ndarray) -> np.ndarray:
    """[K, 2 or 3] MapTR-axes points -> the same shape in our GT frame (x forward, y left, z
    kept): nuScenes (x right, y forward) = (-y, x) inverted; AV2 shares our axes (the
    profile's `maptr_axes`)."""
    return get_profile(dataset).from_maptr_axes(points)


def sample_id_of_token(dataset: str, token: str) -> str:
    """The cache's sample id of a MapTR sample token (AV2: `log_` + `ts` -> `log/ts`)."""
    return get_profile(dataset).sample_id_of_token(token)


def import_maptr_results(
    results_path: str | Path,
    gt_dir: str | Path,
    *,
    skip_unknown_classes: bool = False,
    progress: bool = False,
) -> ImportedResults:
    """Read a MapTR result JSON and match it to the GT cache `gt_dir` (see the module doc).

    Duplicate records, tokens not in the cache, malformed vectors, non-finite values and
    (unless `skip_unknown_classes`) classes the cache does not know are InputErrors.
    `progress` shows a tqdm bar (stderr) over the records.
    """
    path = str(results_path)
    cache = MapCache(gt_dir, columns=["sample_id"])
    dataset = _layout_dataset(str(cache.manifest.get("dataset", "")), str(gt_dir))
    known_ids = set(cache.sample_ids)
    classes = cache.config.classes
    records = _records(_load_json(path), path)
    predictions: dict[str, PredFrame] = {}
    skipped: dict[str, int] = {}
    widths = _PointWidths(path)
    bar = tqdm(records, desc="import", unit="sample", disable=not progress)
    for position, record in enumerate(bar):
        where = f"results[{position}]"
        if not isinstance(record, dict) or not isinstance(record.get("sample_token"), str):
            raise InputError(path, where, "a result record needs a string 'sample_token'")
        token = record["sample_token"]
        where = f"results[{position}] (sample_token {token!r})"
        try:
            sample_id = sample_id_of_token(dataset, token)
        except ValueError as error:
            raise InputError(path, where, str(error)) from error
        if sample_id not in known_ids:
            raise InputError(
                path, where, f"sample id {sample_id!r} is not in the GT cache {gt_dir}"
            )
        if sample_id in predictions:
            raise InputError(path, where, "a second record for this sample")
        vectors = record.get("vectors")
        if not isinstance(vectors, list):
            raise InputError(path, where, "'vectors' must be a list")
        predictions[sample_id] = _frame(
            vectors,
            dataset,
            classes,
            path,
            where,
            skipped if skip_unknown_classes else None,
            widths,
        )
    return ImportedResults(
        predictions,
        dataset,
        dict(sorted(skipped.items())),
        len(known_ids - set(predictions)),
        widths.dims,
    )


class _PointWidths:
    """The coordinates per point of the file's imported vectors: one width for all of them,
    an InputError naming the first vector that differs from the earlier ones."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.first: tuple[int, str] | None = None

    def check(self, width: int, at: str) -> None:
        if self.first is None:
            self.first = (width, at)
        elif width != self.first[0]:
            raise InputError(
                self.path,
                at,
                f"'pts' has {width} coordinates per point but {self.first[1]} has "
                f"{self.first[0]}: a results file is all 2D or all 3D",
            )

    @property
    def dims(self) -> int:
        return 2 if self.first is None else self.first[0]


def _layout_dataset(name: str, gt_dir: str) -> str:
    if name in dataset_names():
        return name
    raise InputError(
        Path(gt_dir) / "manifest.json",
        None,
        f"dataset {name!r}: want {' or '.join(dataset_names())}",
    )


def _load_json(path: str) -> Any:
    try:
        with open(path, encoding="utf-8") as handle:
            return json.load(handle)
    except OSError as error:
        raise InputError(path, None, f"cannot read the results file: {error}") from error
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise InputError(path, None, f"malformed JSON: {error}") from error


def _records(document: Any, path: str) -> list[Any]:
    if not isinstance(document, dict) or not isinstance(document.get("results"), list):
        raise InputError(
            path, None, "want a JSON object with a 'results' list (MapTR's format_results)"
        )
    return document["results"]


def _frame(
    vectors: Iterable[Any],
    dataset: str,
    known: tuple[str, ...],
    path: str,
    where: str,
    skipped: dict[str, int] | None,
    widths: _PointWidths,
) -> PredFrame:
    classes: list[int] = []
    scores: list[float] = []
    polylines: list[np.ndarray] = []
    for index, vector in enumerate(vectors):
        at = f"{where} vector {index}"
        if not isinstance(vector, dict):
            raise InputError(path, at, "a vector must be a JSON object")
        class_id, name = _class_of(vector, known, path, at)
        if class_id is None:
            if skipped is None:
                raise InputError(
                    path,
                    at,
                    f"class {name!r} is not one of the cache's {list(known)} "
                    "(--skip-unknown-classes drops and counts such predictions)",
                )
            skipped[name] = skipped.get(name, 0) + 1
            continue
        classes.append(class_id)
        scores.append(_score_of(vector, path, at))
        points = _points_of(vector, path, at)
        widths.check(points.shape[1], at)
        polylines.append(gt_frame_from_maptr(dataset, points))
    return (
        np.array(classes, dtype=np.int64),
        np.array(scores, dtype=np.float64),
        polylines,
    )


def _class_of(
    vector: dict[str, Any], known: tuple[str, ...], path: str, at: str
) -> tuple[int | None, str]:
    """(our class id or None when the cache's classes `known` lack it, its name): by
    `cls_name`, which holds whatever the model's config ordered its classes as, else by
    `type` as a class id (MapTRv2's labels are ours: centerline is 3)."""
    name = vector.get("cls_name")
    if name is not None:
        if not isinstance(name, str):
            raise InputError(path, at, f"'cls_name' must be a string, got {name!r}")
        return (ALL_CLASS_NAMES.index(name) if name in known else None), name
    label = vector.get("type")
    if isinstance(label, bool) or not isinstance(label, int):
        raise InputError(path, at, f"needs 'cls_name' or an integer 'type', got {label!r}")
    if label < 0:
        raise InputError(path, at, f"'type' {label} is negative")
    if label < len(ALL_CLASS_NAMES) and ALL_CLASS_NAMES[label] in known:
        return label, ALL_CLASS_NAMES[label]
    return None, f"type {label}"


# The predictions file stores float32: a larger magnitude would be written as +-inf.
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _score_of(vector: dict[str, Any], path: str, at: str) -> float:
    score = vector.get("confidence_level")
    if (
        isinstance(score, bool)
        or not isinstance(score, int | float)
        or not math.isfinite(score)
        or abs(score) > _FLOAT32_MAX
    ):
        raise InputError(
            path, at, f"'confidence_level' must be a finite float32 number, got {score!r}"
        )
    return float(score)


def _points_of(vector: dict[str, Any], path: str, at: str) -> np.ndarray:
    try:
        points = np.array(vector.get("pts"), dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(path, at, f"'pts' is not a list of [x, y(, z)] points: {error}") from error
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InputError(
            path, at, f"'pts' must be [K, 2] or [K, 3] points, got shape {points.shape}"
        )
    if len(points) < 2:
        raise InputError(path, at, f"'pts' has {len(points)} point(s), needs >= 2")
    if not np.isfinite(points).all():
        raise InputError(path, at, "'pts' has non-finite coordinates")
    too_large = np.abs(points) > _FLOAT32_MAX
    if too_large.any():
        value = points[too_large][0]
        raise InputError(
            path, at, f"'pts' has a coordinate ({value!r}) too large for float32 (it would be inf)"
        )
    count = vector.get("pts_num")
    if count is not None and count != len(points):
        raise InputError(path, at, f"'pts_num' is {count!r} but 'pts' has {len(points)} points")
    return points
