"""`prepare_av2`: convert an Argoverse 2 sensor split into a GT cache.

    prepare_av2 --root ROOT --split SPLIT --out DIR [--frames sensor|poses] [--hz 10]
                [--include-failed-logs] [--workers N] [--limit N] [--overwrite]
                [--num-points N] [--roi 60x30] [--resolution 0.3] [--thickness 3]
                [--executor local|ray [--ray-address ADDRESS]] ...

ROOT holds split folders (ROOT/SPLIT/<log_id>/...) or is one split folder. `--frames sensor`
(default) makes one sample per lidar sweep with all seven ring-camera images; `--frames poses`
one per 1/hz tick of the ego poses, for logs shipped without sensor files. Resumable: a rerun
into the same DIR converts only what is missing. Exit codes: 0 done, 1 failed, 2 bad arguments
or bad input (a log with bad input is reported by name and file; the other logs are written).
"""

from __future__ import annotations

import argparse
import sys
from importlib import metadata
from pathlib import Path

from mapdata.cli.common import (
    add_conversion_options,
    config_from_args,
    convert_to_cache,
    validate_conversion_args,
)
from mapdata.cli.function_converter import FunctionConverter
from mapdata.converters.av2 import DATASET, convert_log, iter_tasks, list_logs
from mapdata.converters.av2_frames import FRAME_MODES
from mapdata.errors import InputError

PROG = "prepare_av2"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Argoverse 2 sensor logs -> vectorized map GT cache."
    )
    parser.add_argument("--root", required=True, type=Path, help="dataset root or split folder")
    parser.add_argument("--split", required=True, help="train, val or test")
    parser.add_argument("--out", required=True, type=Path, help="cache directory")
    parser.add_argument(
        "--frames",
        choices=FRAME_MODES,
        default="sensor",
        help="sensor: lidar sweeps with all ring cameras; poses: 1/hz ticks of the ego poses",
    )
    parser.add_argument("--hz", type=float, default=10.0, help="frame rate of --frames poses")
    parser.add_argument(
        "--include-failed-logs",
        action="store_true",
        help="also convert the logs the baseline drops for broken maps",
    )
    add_conversion_options(parser, default_origin="ego")
    return parser


def _fail(message: str) -> int:
    print(f"{PROG}: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.origin != "ego":
        return _fail("AV2 GT is built in the ego frame: --origin must be ego")
    if not args.hz > 0:
        return _fail("--hz must be positive")
    problem = validate_conversion_args(args)
    if problem is not None:
        return _fail(problem)
    try:
        config = config_from_args(args)
    except ValueError as error:
        return _fail(str(error))
    try:
        listing = list_logs(args.root, args.split, args.include_failed_logs)
        tasks = iter_tasks(
            args.root,
            args.split,
            config=config,
            frames=args.frames,
            hz=args.hz,
            include_failed_logs=args.include_failed_logs,
        )
    except InputError as error:
        return _fail(f"bad input: {error}")
    if not tasks:
        return _fail(f"bad input: no AV2 logs in {listing.split_dir}")
    try:
        converter = FunctionConverter(DATASET, {"av2": metadata.version("av2")}, convert_log)
        summary = convert_to_cache(args, config, converter, tasks, desc=f"{PROG} {args.split}")
    except InputError as error:
        return _fail(f"bad input: {error}")
    excluded = f", excluded {len(listing.excluded)} failed-list logs" if listing.excluded else ""
    print(f"{PROG}: {summary.line()}{excluded}")
    return summary.exit_code


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
