"""`evaluate`: Chamfer-distance AP of predictions against GT, frames aligned by sample id.

The in-memory API (the trainer calls it; `evaluate_map` wraps it). Frames are processed in
fixed-size batches of sample ids in sorted order, optionally in a process pool; the batching
does not depend on the number of workers, so results are identical for any `workers`.
Distances are 2D (x, y) by default, or 3D (x, y, z: the baseline's AV2 3D protocol, lines
resampled by their 2D arc length with z interpolated) with `dims=3`. The `scoring` (a protocol
applied to the cache's ROI, `mapdata.eval.protocol`) sets the points per resampled line and the
named mean APs; the default is MapTR's (docs/gt_rules.md).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from mapdata.errors import InputError
from mapdata.eval.ap import EvalResult, average_precision, mean_ap
from mapdata.eval.matching import LineSet, greedy_true_positives, nearest_gt
from mapdata.eval.protocol import MAPTR_SCORING, Scoring
from mapdata.eval.resample import resample_flat_coordinates
from mapdata.types import ALL_CLASS_NAMES, CLASS_NAMES

# (classes int [N], polylines: N arrays [K >= 2, >= dims], x/y (and z when dims is 3) used)
GTFrame = tuple[np.ndarray, Sequence[np.ndarray]]
# (classes int [M], scores float [M], polylines: M arrays [L >= 2, >= dims])
PredFrame = tuple[np.ndarray, np.ndarray, Sequence[np.ndarray]]

FRAMES_PER_BATCH = 32


@dataclass(frozen=True)
class _Lines:
    """Polylines of a batch stored end to end: frame [N], class_id [N], counts [N], vertices
    [T, dims]."""

    frame: np.ndarray
    class_id: np.ndarray
    counts: np.ndarray
    vertices: np.ndarray


@dataclass(frozen=True)
class _Batch:
    gt: _Lines
    pred: _Lines
    pred_score: np.ndarray
    thresholds: np.ndarray
    num_points: int


@dataclass(frozen=True)
class _BatchOutcome:
    """Per prediction of the batch: frame, position in its frame, class, score, TP flags."""

    frame: np.ndarray
    rank: np.ndarray
    class_id: np.ndarray
    score: np.ndarray
    true_positive: np.ndarray
    gt_class: np.ndarray


def evaluate(
    gt: Mapping[str, GTFrame],
    pred: Mapping[str, PredFrame],
    thresholds: Sequence[float] | None = None,
    *,
    classes: Sequence[str] = CLASS_NAMES,
    workers: int = 1,
    progress: bool = False,
    gt_source: str = "<gt>",
    pred_source: str = "<predictions>",
    dims: int = 2,
    scoring: Scoring = MAPTR_SCORING,
) -> EvalResult:
    """AP per class and threshold and the scoring's mean APs (default MapTR's mAP_1 and mAP_2,
    docs/gt_rules.md, "Evaluation"; `scoring` may be another protocol's, `Protocol.scoring(roi)`).

    `classes` names the scored classes (a GT cache's `config.classes`, or a subset): AP for
    each, mAPs over them. GT of other classes is not scored; a prediction of another class is
    an InputError naming it (`evaluate_map --classes` drops those first). `thresholds`
    chooses the AP columns of the result (default: every threshold of the scoring's mean
    APs); the mean APs always use their own sets.
    Predictions for a sample id absent from `gt` raise InputError naming it; a GT frame
    without predictions counts its GT as missed. `gt_source` / `pred_source` name the inputs
    in error messages (the CLI passes the file paths). `dims` 2 scores x, y; 3 scores x, y, z
    (every polyline then needs 3 columns, an InputError naming it otherwise).
    """
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    scored = scored_class_ids(classes)
    requested = _check_thresholds(scoring.ap_thresholds if thresholds is None else thresholds)
    evaluated = tuple(sorted(set(requested) | set(scoring.ap_thresholds)))
    unknown = sorted(set(pred) - set(gt))
    if unknown:
        raise InputError(
            pred_source,
            unknown[0],
            f"{len(unknown)} prediction sample id(s) are not in the ground truth {gt_source}",
        )
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    sample_ids = sorted(gt)
    batches = _batches(
        gt,
        pred,
        sample_ids,
        np.asarray(evaluated),
        scored,
        (gt_source, pred_source),
        dims,
        scoring.num_points,
    )
    num_batches = -(-len(sample_ids) // FRAMES_PER_BATCH)
    outcomes: list[_BatchOutcome] = []
    with tqdm(total=num_batches, desc="evaluate", unit="batch", disable=not progress) as bar:
        for outcome in _run(batches, workers):
            outcomes.append(outcome)
            bar.update()
    return _summarize(outcomes, scored, evaluated, requested, len(sample_ids), dims, scoring)


def scored_class_ids(classes: Sequence[str]) -> tuple[int, ...]:
    """Class ids of `classes` (names of ALL_CLASS_NAMES), in id order; ValueError when one is
    unknown, repeated, or none is given."""
    names = tuple(classes)
    unknown = [name for name in names if name not in ALL_CLASS_NAMES]
    if unknown or not names or len(set(names)) != len(names):
        raise ValueError(
            f"classes must be distinct names of {list(ALL_CLASS_NAMES)}, got {list(names)}"
        )
    return tuple(sorted(ALL_CLASS_NAMES.index(name) for name in names))


def _check_thresholds(thresholds: Sequence[float]) -> tuple[float, ...]:
    values = tuple(float(t) for t in thresholds)
    if not values:
        raise ValueError("at least one threshold is needed")
    if any(not np.isfinite(t) or t <= 0 for t in values):
        raise ValueError(f"thresholds must be finite and > 0, got {list(values)}")
    if len(set(values)) != len(values):
        raise ValueError(f"thresholds must be distinct, got {list(values)}")
    return values


def _run(batches: Iterator[_Batch], workers: int) -> Iterator[_BatchOutcome]:
    if workers == 1:
        yield from map(match_batch, batches)
        return
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        yield from pool.imap(match_batch, batches)


def match_batch(batch: _Batch) -> _BatchOutcome:
    """Resample, find nearest GT and greedy-match one batch of frames (runs in a worker);
    3D when the batch's vertices have 3 columns."""
    dims = batch.gt.vertices.shape[1]
    gt = LineSet(
        batch.gt.frame,
        batch.gt.class_id,
        *resample_flat_coordinates(batch.gt.vertices, batch.gt.counts, batch.num_points, dims),
    )
    pred = LineSet(
        batch.pred.frame,
        batch.pred.class_id,
        *resample_flat_coordinates(batch.pred.vertices, batch.pred.counts, batch.num_points, dims),
    )
    best, best_cd = nearest_gt(pred, gt, batch.thresholds)
    true_positive = greedy_true_positives(
        pred.frame, batch.pred_score, best, best_cd, batch.thresholds
    )
    first_of_frame = np.searchsorted(pred.frame, pred.frame, side="left")
    return _BatchOutcome(
        frame=pred.frame,
        rank=np.arange(len(pred.frame)) - first_of_frame,
        class_id=pred.class_id,
        score=batch.pred_score,
        true_positive=true_positive,
        gt_class=gt.class_id,
    )


def _batches(
    gt: Mapping[str, GTFrame],
    pred: Mapping[str, PredFrame],
    sample_ids: list[str],
    thresholds: np.ndarray,
    scored: tuple[int, ...],
    sources: tuple[str, str],
    dims: int,
    num_points: int,
) -> Iterator[_Batch]:
    gt_source, pred_source = sources
    for start in range(0, len(sample_ids), FRAMES_PER_BATCH):
        ids = sample_ids[start : start + FRAMES_PER_BATCH]
        frames = list(range(start, start + len(ids)))
        with_pred = [(frame, sid) for frame, sid in zip(frames, ids, strict=True) if sid in pred]
        pred_ids = [sid for _, sid in with_pred]
        scores = [np.asarray(pred[sid][1], np.float64) for sid in pred_ids]
        pred_lines = _lines(
            [(pred[sid][0], pred[sid][2]) for sid in pred_ids],
            pred_ids,
            [frame for frame, _ in with_pred],
            pred_source,
            "prediction",
            scored,
            dims,
        )
        for sid, score, (classes, _, _) in zip(
            pred_ids, scores, (pred[sid] for sid in pred_ids), strict=True
        ):
            _check_scores(score, len(classes), sid, pred_source)
        yield _Batch(
            gt=_lines(
                [gt[sid] for sid in ids],
                ids,
                frames,
                gt_source,
                "GT",
                tuple(range(len(ALL_CLASS_NAMES))),
                dims,
            ),
            pred=pred_lines,
            pred_score=np.concatenate([np.zeros(0), *scores]),
            thresholds=thresholds,
            num_points=num_points,
        )


def _lines(
    parts: list[tuple[np.ndarray, Sequence[np.ndarray]]],
    sample_ids: list[str],
    frames: list[int],
    source: str,
    what: str,
    allowed: tuple[int, ...],
    dims: int,
) -> _Lines:
    """Validate and join the (classes, polylines) of some frames into one `_Lines`; class ids
    must be among `allowed`.

    Checks run on the joined arrays; only when one fails are frames looked at one by one to
    name the sample and the element.
    """
    classes = [np.asarray(c) for c, _ in parts]
    polylines = [line for _, lines in parts for line in lines]
    lines_per_frame = np.array([len(lines) for _, lines in parts], np.int64)
    for class_id, count, sid in zip(classes, lines_per_frame, sample_ids, strict=True):
        if class_id.shape != (count,):
            raise InputError(
                source, sid, f"{what} classes of shape {class_id.shape} for {count} polylines"
            )
    class_id = np.concatenate([np.zeros(0, np.int64), *(c for c in classes if c.size)])
    first_line = np.concatenate(([0], np.cumsum(lines_per_frame)))

    def where(line: int) -> tuple[str, int]:
        frame = int(np.searchsorted(first_line, line, side="right") - 1)
        return sample_ids[frame], line - int(first_line[frame])

    if not np.issubdtype(class_id.dtype, np.integer):
        raise InputError(source, None, f"{what} classes must be integers, got {class_id.dtype}")
    bad = np.flatnonzero(~np.isin(class_id, allowed))
    if len(bad):
        sid, index = where(int(bad[0]))
        raise InputError(
            source,
            sid,
            f"{what} {index}: {describe_class(int(class_id[bad[0]]))} is not among the "
            f"classes {_named(allowed)}",
        )
    counts = np.fromiter(map(len, polylines), np.int64, len(polylines))
    short = np.flatnonzero(counts < 2)
    if len(short):
        sid, index = where(int(short[0]))
        raise InputError(
            source, sid, f"{what} {index}: polyline has {counts[short[0]]} point(s), needs >= 2"
        )
    vertices = _join_vertices(polylines, where, source, what, dims)
    finite = np.isfinite(vertices).all(axis=1)
    if not finite.all():
        vertex = int(np.flatnonzero(~finite)[0])
        sid, index = where(int(np.searchsorted(np.cumsum(counts), vertex, side="right")))
        raise InputError(source, sid, f"{what} {index}: polyline has non-finite coordinates")
    return _Lines(
        frame=np.repeat(np.asarray(frames, np.int64), lines_per_frame),
        class_id=class_id.astype(np.int64),
        counts=counts,
        vertices=vertices,
    )


def describe_class(class_id: int) -> str:
    """'class id 3 (centerline)', or 'class id 7' for an id no class has."""
    if 0 <= class_id < len(ALL_CLASS_NAMES):
        return f"class id {class_id} ({ALL_CLASS_NAMES[class_id]})"
    return f"class id {class_id}"


def _named(class_ids: Sequence[int]) -> str:
    return ", ".join(f"{i} {ALL_CLASS_NAMES[i]}" for i in class_ids)


def _join_vertices(
    polylines: list[np.ndarray],
    where: Callable[[int], tuple[str, int]],
    source: str,
    what: str,
    dims: int,
) -> np.ndarray:
    """All vertices end to end as float64 [T, dims] (the first dims columns of [K, >= dims]
    polylines)."""
    if not polylines:
        return np.zeros((0, dims))
    try:
        vertices = np.concatenate(polylines, axis=0, dtype=np.float64)
        if vertices.ndim == 2 and vertices.shape[1] >= dims:
            return vertices[:, :dims]
    except ValueError:
        pass  # mixed widths or bad shapes: look at each polyline below
    arrays = [np.asarray(p, np.float64) for p in polylines]
    for line, array in enumerate(arrays):
        if array.ndim != 2 or array.shape[1] < dims:
            sid, index = where(line)
            hint = " (3D scoring needs x, y, z)" if dims == 3 else ""
            raise InputError(
                source,
                sid,
                f"{what} {index}: polyline of shape {array.shape}, want [K, {dims}]{hint}",
            )
    return np.concatenate([array[:, :dims] for array in arrays])


def _check_scores(score: np.ndarray, num_classes: int, sample_id: str, source: str) -> None:
    if score.shape != (num_classes,):
        raise InputError(
            source, sample_id, f"{num_classes} prediction classes but {score.size} scores"
        )
    if not np.isfinite(score).all():
        index = int(np.flatnonzero(~np.isfinite(score))[0])
        raise InputError(source, sample_id, f"prediction {index}: score is not finite")


def _summarize(
    outcomes: list[_BatchOutcome],
    scored: tuple[int, ...],
    evaluated: tuple[float, ...],
    requested: tuple[float, ...],
    num_samples: int,
    dims: int,
    scoring: Scoring,
) -> EvalResult:
    frame = np.concatenate([o.frame for o in outcomes] or [np.zeros(0, np.int64)])
    rank = np.concatenate([o.rank for o in outcomes] or [np.zeros(0, np.int64)])
    class_id = np.concatenate([o.class_id for o in outcomes] or [np.zeros(0, np.int64)])
    score = np.concatenate([o.score for o in outcomes] or [np.zeros(0)])
    true_positive = np.concatenate(
        [o.true_positive for o in outcomes] or [np.zeros((0, len(evaluated)), bool)]
    )
    gt_class = np.concatenate([o.gt_class for o in outcomes] or [np.zeros(0, np.int64)])

    all_ap: dict[str, dict[float, float]] = {}
    num_gt: dict[str, int] = {}
    num_pred: dict[str, int] = {}
    for class_index in scored:
        name = ALL_CLASS_NAMES[class_index]
        mine = np.flatnonzero(class_id == class_index)
        # Pooled ranking: score descending; ties by sample id order, then position in frame.
        order = mine[np.lexsort((rank[mine], frame[mine], -score[mine]))]
        num_gt[name] = int(np.count_nonzero(gt_class == class_index))
        num_pred[name] = len(mine)
        all_ap[name] = {
            t: average_precision(true_positive[order, column], num_gt[name])
            for column, t in enumerate(evaluated)
        }
    ap = {name: {t: per[t] for t in requested} for name, per in all_ap.items()}
    return EvalResult(
        ap=ap,
        mean_aps={name: mean_ap(all_ap, t) for name, t in scoring.mean_aps.items()},
        num_samples=num_samples,
        num_gt=num_gt,
        num_pred=num_pred,
        scoring=scoring,
        dims=dims,
    )
