"""`import_maptr_results`: a MapTR-family result JSON -> mapdata's predictions Parquet.

    import_maptr_results --results RESULTS.json --gt CACHE_DIR --out PRED.parquet
                         [--skip-unknown-classes]

RESULTS.json is what the baseline's `format_results` writes (nuscmap_results.json /
av2map_results.json); CACHE_DIR the GT cache of the same split, which gives the sample ids and
the dataset's axes. Points with z (AV2's code_size 3) are written as 3D predictions, which
`evaluate_map` scores in 3D on a 3D cache. Then `evaluate_map --gt CACHE_DIR --pred
PRED.parquet` scores the model.
Exit codes: 0 done, 1 failed (cannot write), 2 bad arguments or bad input (the message names
the file, the record and the problem).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mapdata.errors import InputError

PROG = "import_maptr_results"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="MapTR-family result JSON -> mapdata predictions Parquet."
    )
    parser.add_argument("--results", required=True, type=Path, help="MapTR result JSON")
    parser.add_argument("--gt", required=True, type=Path, help="GT cache directory")
    parser.add_argument("--out", required=True, type=Path, help="predictions Parquet to write")
    parser.add_argument(
        "--skip-unknown-classes",
        action="store_true",
        help="drop (and count) predictions of classes the cache lacks, e.g. centerline; "
        "default: such a prediction is bad input",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from mapdata.compat.maptr_results import import_maptr_results  # after parsing: light --help
    from mapdata.eval.predictions import write_predictions

    started = time.perf_counter()
    try:
        imported = import_maptr_results(
            args.results, args.gt, skip_unknown_classes=args.skip_unknown_classes, progress=True
        )
    except InputError as error:
        print(f"{PROG}: bad input: {error}", file=sys.stderr)
        return 2
    try:
        write_predictions(args.out, imported.predictions, dims=imported.dims)
    except OSError as error:
        print(f"{PROG}: cannot write {args.out}: {error}", file=sys.stderr)
        return 1
    skipped = sum(imported.skipped_by_class.values())
    details = ", ".join(f"{name}: {count}" for name, count in imported.skipped_by_class.items())
    print(
        f"imported {len(imported.predictions)} samples, {imported.num_predictions} predictions "
        f"({imported.dataset}, {imported.dims}D points) into {args.out}; "
        f"skipped {skipped} predictions"
        + (f" ({details})" if details else "")
        + f"; {imported.gt_without_result} GT samples without a result record;"
        f" {time.perf_counter() - started:.1f} s"
    )
    return 0


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
