"""`mapdata show DIR [--sample ID | --index I] [--out PNG] [--pred FILE] [--cameras | --tracks
[N]]`: one sample as a PNG, top-down; with `--cameras` also drawn into every camera image; with
`--tracks N` N consecutive frames of its scene coloured by track id."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from mapdata.errors import InputError
from mapdata.viz.render import DEFAULT_SCALE, DEFAULT_SCORE_THRESHOLD, save_png
from mapdata.viz.source import png_name, show_cameras, show_sample
from mapdata.viz.tracks import DEFAULT_FRAMES, render_tracks, scene_window

T = TypeVar("T")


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
        "--cameras",
        action="store_true",
        help="also draw the GT (and predictions) into every camera image, beside the top-down "
        "view, to ./<sample-id>_cameras.png unless --out (default: off)",
    )
    parser.add_argument(
        "--root",
        type=Path,
        metavar="DIR",
        help="dataset root of the images (default: the one the cache recorded), with --cameras",
    )
    parser.add_argument(
        "--side-by-side",
        action="store_true",
        help="GT and predictions in two panels with metre axes (needs --pred) (default: off)",
    )
    parser.add_argument(
        "--tracks",
        type=int,
        nargs="?",
        const=DEFAULT_FRAMES,
        metavar="N",
        help=f"N consecutive frames of the sample's scene side by side (default {DEFAULT_FRAMES}),"
        " each element coloured and labelled by its track id (docs/tracks.md)",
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
    if args.tracks is not None:
        return _show_tracks(args)
    if args.side_by_side and args.pred is None:
        print("mapdata show: --side-by-side needs --pred FILE", file=sys.stderr)
        return 2
    if args.root is not None and not args.cameras:
        print("mapdata show: --root needs --cameras", file=sys.stderr)
        return 2
    if args.cameras and args.side_by_side:
        print(
            "mapdata show: --cameras and --side-by-side are two pictures: give one", file=sys.stderr
        )
        return 2
    if args.cameras:
        return _show_cameras(args)
    shown = _drawn(
        lambda: show_sample(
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
    )
    if isinstance(shown, int):
        return shown
    if shown.predictions_missing:
        print(
            f"mapdata show: {args.pred} has no predictions for {shown.sample_id}", file=sys.stderr
        )
    print(shown.path)
    return 0


def _drawn(draw: Callable[[], T]) -> T | int:
    """`draw()`, or the exit code of its failure (bad input 2, a file it cannot write 1),
    said in one line."""
    try:
        return draw()
    except InputError as error:
        print(f"mapdata show: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"mapdata show: {error}", file=sys.stderr)
        return 1


def _show_cameras(args: argparse.Namespace) -> int:
    shown = _drawn(
        lambda: show_cameras(
            args.cache,
            args.out,
            sample_id=args.sample,
            index=args.index,
            predictions_path=args.pred,
            score_threshold=args.score_threshold,
            root=args.root,
            show_mask=not args.no_mask,
        )
    )
    if isinstance(shown, int):
        return shown
    if shown.predictions_missing:
        print(
            f"mapdata show: {args.pred} has no predictions for {shown.sample_id}", file=sys.stderr
        )
    if shown.calibration_only:
        print(
            f"mapdata show: {shown.sample_id} has no camera records: cameras from its log's "
            "calibration at the sample's time",
            file=sys.stderr,
        )
    if shown.blank:
        print(
            f"mapdata show: {shown.blank} of {shown.cameras} camera images not found: drawn "
            "on blank canvases",
            file=sys.stderr,
        )
    print(shown.path)
    return 0


def _show_tracks(args: argparse.Namespace) -> int:
    if not 1 <= args.tracks <= 12:
        print(
            f"mapdata show: --tracks must be in [1, 12] frames, got {args.tracks}", file=sys.stderr
        )
        return 2
    if args.pred is not None or args.sample is not None or args.side_by_side or args.cameras:
        print(
            "mapdata show: --tracks takes --index, not --sample, --pred, --side-by-side or "
            "--cameras",
            file=sys.stderr,
        )
        return 2

    def draw() -> Path:
        samples, config = scene_window(args.cache, args.index or 0, args.tracks)
        image = render_tracks(samples, config, args.scale)
        out = args.out or Path(png_name(samples[0].sample_id).replace(".png", "_tracks.png"))
        return save_png(image, out)

    path = _drawn(draw)
    if isinstance(path, int):
        return path
    print(path)
    return 0


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
