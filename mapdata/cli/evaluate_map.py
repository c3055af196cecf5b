"""`evaluate_map`: Chamfer-distance AP of a predictions file against a GT cache.

    evaluate_map --gt CACHE_DIR --pred PRED.parquet [--thresholds 0.2,0.5,1.0,1.5]
                 [--json OUT] [--workers N] [--interval K] [--interval-scope split|scene]
                 [--classes divider,ped_crossing,boundary] [--dims 2|3]
                 [--protocol maptr|streammapnet] [--raster-iou [--raster-min-score S]]
                 [--by-leakage [--leak-distance M]]

Prints a table (AP per class per threshold, mAP_1, mAP_2) and writes the JSON of docs/design.md.
`--protocol` picks the scoring (mapdata/eval/protocols/*.json; default maptr, docs/gt_rules.md's):
streammapnet resamples to 200 points and takes one mAP over thresholds set by the cache's ROI
(a ROI it has none for exits 2). `--raster-iou` adds the per-class IoU of the rasterized
predictions against the cache's masks; `--by-leakage` adds the APs of leaking and
non-leaking samples (the cache's nearest_train_m below / not below --leak-distance; a cache
without it exits 2, before the evaluation).
Distances are 3D (x, y, z; the baseline's AV2 3D protocol) when the predictions are 3D and
the GT cache is (some z != 0), else 2D; one note says which and why; `--dims` overrides
(`--dims 3` needs 3D predictions); the JSON records the dims used.
Scores every class of the GT cache (its config's classes; four with centerlines), mAP over
those; a prediction of a class the cache lacks exits 2 naming it. `--classes` scores only
the named classes (each must be in the cache) and ignores the predictions of every other
class (one note with their counts by class).
Predictions for cache frames outside the --interval selection are ignored (one note); GT
frames without predictions count as missed (one warning with their count); an empty GT cache,
a predictions file without rows, or predictions for frames not in the cache exit 2.
`--json` must name a writable file (not a directory, in an existing directory): checked first.
Exit codes: 0 done, 1 failed, 2 bad arguments or bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from mapdata.errors import InputError
from mapdata.eval.protocol import PROTOCOLS, ProtocolError, load_protocol
from mapdata.types import ALL_CLASS_NAMES, INTERVAL_SCOPES

if TYPE_CHECKING:
    from mapdata.eval.ap import EvalResult
    from mapdata.eval.gt import GTSelection
    from mapdata.eval.leakage import LeakageParts
    from mapdata.eval.protocol import Scoring

# Matches mapdata.eval.leakage.DEFAULT_LEAK_DISTANCE_M (a test checks), kept here so that
# parsing loads no evaluator.
DEFAULT_LEAK_DISTANCE_M = 5.0


def parse_thresholds(text: str) -> tuple[float, ...]:
    """`0.5,1.0,1.5` -> (0.5, 1.0, 1.5); each finite and > 0, no repeats."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"bad --thresholds {text!r}: {error}") from error
    if any(not (v > 0 and v != float("inf")) for v in values) or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(
            f"bad --thresholds {text!r}: want distinct finite metres > 0, e.g. 0.5,1.0,1.5"
        )
    return values


def parse_class_names(text: str) -> tuple[str, ...]:
    """`divider,boundary` -> ('divider', 'boundary'): distinct known class names."""
    names = tuple(part.strip() for part in text.split(","))
    unknown = [name for name in names if name not in ALL_CLASS_NAMES]
    if unknown or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"bad --classes {text!r}: want distinct names of {','.join(ALL_CLASS_NAMES)}"
        )
    return names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evaluate_map", description="Chamfer-distance AP of map predictions."
    )
    parser.add_argument("--gt", required=True, type=Path, help="cache directory (manifest.json)")
    parser.add_argument("--pred", required=True, type=Path, help="predictions Parquet file")
    parser.add_argument(
        "--thresholds",
        type=parse_thresholds,
        default=None,
        help="AP columns in metres (default: the protocol's, 0.2,0.5,1.0,1.5 for maptr); "
        "its mean APs use their own sets",
    )
    parser.add_argument(
        "--json", type=Path, default=None, help="write the result JSON here (default: none)"
    )
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument(
        "--interval",
        type=int,
        default=None,
        help="evaluate every k-th frame; default: the GT cache's dataset protocol (av2 every "
        "4th of the split sorted by time, nuscenes every frame), as train_mapgr validates",
    )
    parser.add_argument(
        "--interval-scope",
        choices=INTERVAL_SCOPES,
        default="split",
        help="split: every k-th frame of the whole split sorted by timestamp (MapTRv2's "
        "protocol); scene: every k-th frame of each scene; default split",
    )
    parser.add_argument(
        "--classes",
        type=parse_class_names,
        default=None,
        help="score only these classes (comma-separated, each in the GT cache; mAP over them) "
        "and ignore predictions of any other class; default: every class of the GT cache",
    )
    parser.add_argument(
        "--dims",
        type=int,
        choices=(2, 3),
        default=None,
        help="2: Chamfer distance over x, y; 3: over x, y, z (lines resampled by 2D arc length, "
        "z interpolated; needs 3D predictions); default: 3 for 3D predictions on a GT cache "
        "with z, else 2",
    )
    parser.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default="maptr",
        help="maptr (default): 100 points, mAP_1 and mAP_2; streammapnet: 200 points, one mAP "
        "over 0.5/1.0/1.5 m (60 x 30 m ROI) or 1.0/1.5/2.0 m (100 x 50 m)",
    )
    parser.add_argument(
        "--raster-iou",
        action="store_true",
        help="also report the per-class IoU of the rasterized predictions against the "
        "cache's masks (HDMapNet's IoU) (default: off)",
    )
    parser.add_argument(
        "--raster-min-score",
        type=float,
        default=None,
        help="with --raster-iou: draw only predictions scoring at least this (default: all, "
        "as HDMapNet draws every predicted line)",
    )
    parser.add_argument(
        "--by-leakage",
        action="store_true",
        help="also report AP for leaking and non-leaking samples separately (the cache's "
        "nearest_train_m, from prepare_* --nearest-train) (default: off)",
    )
    parser.add_argument(
        "--leak-distance",
        type=float,
        default=DEFAULT_LEAK_DISTANCE_M,
        help="with --by-leakage: a sample leaks when nearest_train_m is below this many "
        "metres (default 5)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    for name in ("workers", "interval"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            print(
                f"evaluate_map: --{name} must be >= 1, got {getattr(args, name)}", file=sys.stderr
            )
            return 2
    problem = _bad_option_values(args)
    if problem:
        print(f"evaluate_map: {problem}", file=sys.stderr)
        return 2
    if args.json is not None:
        problem = _unwritable(args.json)
        if problem:
            print(f"evaluate_map: bad --json {args.json}: {problem}", file=sys.stderr)
            return 2
    # The evaluator and the readers (pyarrow) load after parsing: `--help` stays light.
    from mapdata.eval import evaluate
    from mapdata.eval.frame_protocol import frame_selection
    from mapdata.eval.gt import cache_config, read_gt, read_nearest_train
    from mapdata.eval.leakage import split_by_leakage
    from mapdata.eval.predictions import predictions_dims, read_predictions
    from mapdata.eval.raster_iou import check_per_class_masks
    from mapdata.eval.selection import align_predictions, check_classes, restrict_classes

    started = time.perf_counter()
    try:
        frames = frame_selection(args.gt, args.interval)
        args.interval = frames.interval
        print(f"evaluate_map: {frames.line}", file=sys.stderr)
        config = cache_config(args.gt)
        if args.raster_iou:
            check_per_class_masks(config, args.gt)
        try:
            scoring = load_protocol(args.protocol).scoring(config.roi)
        except ProtocolError as error:
            raise InputError(args.gt, None, f"--protocol {args.protocol}: {error}") from None
        leakage = None
        if args.by_leakage:
            distances = read_nearest_train(
                args.gt, interval=args.interval, interval_scope=args.interval_scope
            )
            leakage = split_by_leakage(distances, args.leak_distance, str(args.gt))
        pred_dims = predictions_dims(args.pred)
        if args.dims == 3 and pred_dims == 2:
            raise InputError(
                args.pred, None, "--dims 3 needs 3D predictions; this file's points are x, y"
            )
        gt = read_gt(args.gt, interval=args.interval, interval_scope=args.interval_scope)
        dims = _scoring_dims(args.dims, pred_dims, gt)
        aligned = align_predictions(gt, read_predictions(args.pred), str(args.gt), str(args.pred))
        classes = _scored_classes(args.classes, gt.classes, str(args.gt))
        predictions = aligned.predictions
        if args.classes is None:
            check_classes(predictions, classes, str(args.gt), str(args.pred))
        else:
            restricted = restrict_classes(predictions, classes)
            predictions = restricted.predictions
            if restricted.dropped:
                counts = ", ".join(f"{n} {name}" for name, n in restricted.dropped.items())
                print(
                    f"evaluate_map: note: ignored {sum(restricted.dropped.values())} predictions "
                    f"of classes outside --classes ({counts})",
                    file=sys.stderr,
                )
        selection = f"--interval {args.interval} --interval-scope {args.interval_scope}"
        if aligned.ignored:
            print(
                f"evaluate_map: note: ignored the predictions of {aligned.ignored} frames "
                f"outside the {selection} selection",
                file=sys.stderr,
            )
        if aligned.missing:
            print(
                f"evaluate_map: warning: {aligned.missing} of {len(gt.frames)} GT frames "
                "have no predictions; their GT counts as missed",
                file=sys.stderr,
            )
        result = evaluate(
            gt.frames,
            predictions,
            args.thresholds,
            classes=classes,
            workers=args.workers,
            progress=True,
            gt_source=str(args.gt),
            pred_source=str(args.pred),
            dims=dims,
            scoring=scoring,
        )
        document = result.to_json_dict()
        document.update(_extra_results(args, gt, predictions, classes, dims, scoring, leakage))
    except InputError as error:
        print(f"evaluate_map: bad input: {error}", file=sys.stderr)
        return 2
    print(result.table())
    _print_extras(document)
    if args.json is not None:
        try:
            args.json.write_text(json.dumps(document, indent=2) + "\n")
        except OSError as error:
            print(f"evaluate_map: cannot write {args.json}: {error}", file=sys.stderr)
            return 1
    seconds = time.perf_counter() - started
    print(
        f"evaluated {result.num_samples} samples, {sum(result.num_pred.values())} predictions "
        f"against {sum(result.num_gt.values())} GT in {result.dims}D in {seconds:.1f} s: "
        f"{result.summary()}"
    )
    return 0


def _bad_option_values(args: argparse.Namespace) -> str | None:
    """The problem with --leak-distance / --raster-min-score, or None."""
    if not (0.0 < args.leak_distance < float("inf")):
        return f"--leak-distance must be finite metres > 0, got {args.leak_distance}"
    if args.raster_min_score is not None and not args.raster_iou:
        return "--raster-min-score needs --raster-iou"
    if args.raster_min_score is not None and not math.isfinite(args.raster_min_score):
        return f"--raster-min-score must be finite, got {args.raster_min_score}"
    return None


def _extra_results(
    args: argparse.Namespace,
    gt: GTSelection,
    predictions: dict,
    classes: tuple[str, ...],
    dims: int,
    scoring: Scoring,
    leakage: LeakageParts | None,
) -> dict:
    """The JSON's `"by_leakage"` (each part scored as the whole is) and `"raster_iou"`, as
    asked for."""
    from mapdata.eval import evaluate
    from mapdata.eval.leakage import evaluate_parts
    from mapdata.eval.raster_iou import raster_iou

    extras: dict = {}
    if leakage is not None:

        def evaluate_part(part_gt: dict, part_pred: dict) -> EvalResult:
            return evaluate(
                part_gt,
                part_pred,
                args.thresholds,
                classes=classes,
                workers=args.workers,
                gt_source=str(args.gt),
                pred_source=str(args.pred),
                dims=dims,
                scoring=scoring,
            )

        extras["by_leakage"] = evaluate_parts(
            gt.frames, predictions, leakage, args.leak_distance, evaluate_part
        )
    if args.raster_iou:
        extras["raster_iou"] = raster_iou(
            args.gt,
            predictions,
            classes,
            interval=args.interval,
            interval_scope=args.interval_scope,
            min_score=args.raster_min_score,
        )
    return extras


def _print_extras(document: dict) -> None:
    """The --by-leakage and --raster-iou lines under the table."""
    by_leakage = document.get("by_leakage")
    if by_leakage is not None:
        distance = by_leakage["leak_distance_m"]
        for part, label in (("leaking", "<"), ("non_leaking", ">=")):
            count = by_leakage["num_samples"][part]
            scored = by_leakage[part]
            means = (
                "no samples"
                if scored is None
                else ", ".join(f"{k} {v:.4f}" for k, v in scored.items() if k.startswith("mAP"))
            )
            print(f"{part} (nearest_train_m {label} {distance:g} m, {count} samples): {means}")
    if "raster_iou" in document:
        cells = ", ".join(f"{name} {iou:.4f}" for name, iou in document["raster_iou"].items())
        print(f"raster IoU: {cells}")


def _unwritable(path: Path) -> str | None:
    """Why `path` cannot be written as a file, or None: a directory, a missing or read-only
    parent directory, a read-only file."""
    if path.is_dir():
        return "is a directory"
    parent = path.parent
    if not parent.is_dir():
        return f"directory {parent} does not exist"
    if path.exists() and not os.access(path, os.W_OK):
        return "the file is read-only"
    try:  # a real probe: permissions, read-only mounts
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as error:
        return f"directory {parent} is not writable ({error.strerror})"
    return None


def _scoring_dims(requested: int | None, pred_dims: int, gt: GTSelection) -> int:
    """The dims to score in (`--dims`, else 3 exactly for 3D predictions on a GT cache with z),
    with one note on stderr saying which and why."""
    cache = "a 3D GT cache (z != 0)" if gt.has_z else "a 2D GT cache (z = 0)"
    if requested is not None:
        dims, why = requested, "--dims"
    elif pred_dims == 3 and gt.has_z:
        dims, why = 3, "the default for 3D predictions on a 3D GT cache"
    elif pred_dims == 3:
        dims, why = 2, "z of the predictions ignored; --dims 3 scores it against z = 0"
    elif gt.has_z:
        dims, why = 2, "the predictions have no z; 3D predictions would score in 3D"
    else:
        dims, why = 2, "the default"
    axes = "x, y, z" if dims == 3 else "x, y"
    print(
        f"evaluate_map: note: scoring in {dims}D ({axes}): {pred_dims}D predictions on {cache}, "
        f"{why}",
        file=sys.stderr,
    )
    return dims


def _scored_classes(
    requested: tuple[str, ...] | None, cache_classes: tuple[str, ...], gt_source: str
) -> tuple[str, ...]:
    """The classes to score, in id order: the cache's, or the requested ones (InputError
    naming one the cache lacks)."""
    if requested is None:
        return cache_classes
    missing = [name for name in requested if name not in cache_classes]
    if missing:
        raise InputError(
            gt_source,
            None,
            f"--classes names {','.join(missing)}, which the GT cache does not have "
            f"(its classes: {','.join(cache_classes)})",
        )
    return tuple(name for name in ALL_CLASS_NAMES if name in requested)


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
