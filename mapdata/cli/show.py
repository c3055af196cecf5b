"""`mapdata show DIR [--sample ID | --index I] [--out PNG] [--pred FILE]`: one sample as a PNG."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mapdata.errors import InputError
from mapdata.viz.render import DEFAULT_SCALE, DEFAULT_SCORE_THRESHOLD
from mapdata.viz.source import show_sample


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mapdata show",
        description="Draw one cached sample top-down (vehicle heading up): GT polylines by "
        "class with direction and endpoints, the BEV mask, the ROI; predictions when given.",
    )
    parser.add_argument("cache", type=Path, metavar="DIR", help="a cache directory")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--sample", metavar="ID", help="sample id (default: the --index row)")
    which.add_argument("--index", type=int, metavar="I", help="row index (default 0)")
    parser.add_argument(
        "--out", type=Path, metavar="PNG", help="output file (default: ./<sample-id>.png)"
    )
    parser.add_argument(
        "--pred",
        type=Path,
        metavar="FILE",
        help="a predictions Parquet file (default: none, GT only)",
    )
    parser.add_argument(
        "--score-threshold",
        type=float,
        default=DEFAULT_SCORE_THRESHOLD,
        metavar="T",
        help=f"draw predictions scoring at least T (default {DEFAULT_SCORE_THRESHOLD})",
    )
    parser.add_argument(
        "--scale",
        type=int,
        default=DEFAULT_SCALE,
        help=f"image pixels per raster pixel (default {DEFAULT_SCALE})",
    )
    parser.add_argument(
        "--no-mask", action="store_true", help="leave out the mask tint (default: off)"
    )
    parser.add_argument(
        "--side-by-side",
        action="store_true",
        help="GT and predictions in two panels with metre axes (needs --pred) (default: off)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:
        return int(stop.code or 0)
    if not 1 <= args.scale <= 32:
        print(f"mapdata show: --scale must be in [1, 32], got {args.scale}", file=sys.stderr)
        return 2
    if args.side_by_side and args.pred is None:
        print("mapdata show: --side-by-side needs --pred FILE", file=sys.stderr)
        return 2
    try:
        shown = show_sample(
            args.cache,
            args.out,
            sample_id=args.sample,
            index=args.index,
            predictions_path=args.pred,
            score_threshold=args.score_threshold,
            scale=args.scale,
            show_mask=not args.no_mask,
            side_by_side=args.side_by_side,
        )
    except InputError as error:
        print(f"mapdata show: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"mapdata show: {error}", file=sys.stderr)
        return 1
    if shown.predictions_missing:
        print(
            f"mapdata show: {args.pred} has no predictions for {shown.sample_id}", file=sys.stderr
        )
    print(shown.path)
    return 0


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
