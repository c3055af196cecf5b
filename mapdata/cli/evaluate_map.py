"""`evaluate_map`: Chamfer-distance AP of a predictions file against a GT cache.

    evaluate_map --gt CACHE_DIR --pred PRED.parquet [--thresholds 0.2,0.5,1.0,1.5]
                 [--json OUT] [--workers N] [--interval K] [--interval-scope split|scene]
                 [--classes divider,ped_crossing,boundary]

Prints a table (AP per class per threshold, mAP_1, mAP_2) and writes the JSON of docs/design.md.
Scores every class of the GT cache (its config's classes; four with centerlines), mAP over
those; a prediction of a class the cache lacks exits 2 naming it. `--classes` scores only
the named classes (each must be in the cache) and ignores the predictions of every other
class (one note with their counts by class).
Predictions for cache frames outside the --interval selection are ignored (one note); GT
frames without predictions count as missed (one warning with their count); an empty GT cache,
a predictions file without rows, or predictions for frames not in the cache exit 2.
Exit codes: 0 done, 1 failed, 2 bad arguments or bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mapdata.cache.reader import INTERVAL_SCOPES
from mapdata.errors import InputError
from mapdata.eval import DEFAULT_THRESHOLDS, evaluate
from mapdata.eval.gt import read_gt
from mapdata.eval.predictions import read_predictions
from mapdata.eval.selection import align_predictions, check_classes, restrict_classes
from mapdata.types import ALL_CLASS_NAMES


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
        default=DEFAULT_THRESHOLDS,
        help="AP columns in metres (default 0.2,0.5,1.0,1.5); mAP_1/mAP_2 use their own sets",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the result JSON here")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument(
        "--interval",
        type=int,
        default=1,
        help="evaluate every k-th frame (the AV2 baseline validates on 4); default 1",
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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    for name in ("workers", "interval"):
        if getattr(args, name) < 1:
            print(
                f"evaluate_map: --{name} must be >= 1, got {getattr(args, name)}", file=sys.stderr
            )
            return 2
    started = time.perf_counter()
    try:
        gt = read_gt(args.gt, interval=args.interval, interval_scope=args.interval_scope)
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
        )
    except InputError as error:
        print(f"evaluate_map: bad input: {error}", file=sys.stderr)
        return 2
    print(result.table())
    if args.json is not None:
        try:
            args.json.write_text(json.dumps(result.to_json_dict(), indent=2) + "\n")
        except OSError as error:
            print(f"evaluate_map: cannot write {args.json}: {error}", file=sys.stderr)
            return 1
    seconds = time.perf_counter() - started
    print(
        f"evaluated {result.num_samples} samples, {sum(result.num_pred.values())} predictions "
        f"against {sum(result.num_gt.values())} GT in {seconds:.1f} s: "
        f"mAP_1 {result.mAP_1:.4f}, mAP_2 {result.mAP_2:.4f}"
    )
    return 0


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
