"""prepare_nuscenes: convert a nuScenes split into a mapdata Parquet cache.

    prepare_nuscenes --root DATAROOT --version v1.0-trainval --split val --out DIR [options]

Progress on stderr, a one-line summary at the end; exit 0 done, 1 a task failed, 2 bad
arguments or bad input. Rerunning resumes where a previous run stopped. `--executor ray`
runs the scenes on Ray (docs/ray.md).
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
from mapdata.converters.nuscenes import (
    DATASET,
    SPLITS,
    convert_scene_chunk,
    iter_tasks,
    preload_devkit,
)
from mapdata.errors import InputError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="prepare_nuscenes", description="Convert a nuScenes split into a mapdata cache."
    )
    parser.add_argument("--root", type=Path, required=True, help="nuScenes dataroot")
    parser.add_argument("--version", required=True, help="table folder, e.g. v1.0-trainval")
    parser.add_argument("--split", required=True, choices=SPLITS)
    parser.add_argument("--out", type=Path, required=True, help="cache directory")
    add_conversion_options(parser, default_origin="lidar")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    problem = validate_conversion_args(args)
    if problem is not None:
        parser.error(problem)
    try:
        config = config_from_args(args)
    except ValueError as error:
        parser.error(str(error))
    try:
        tasks = iter_tasks(args.root, args.version, args.split, config)
    except (InputError, ValueError) as error:
        print(f"prepare_nuscenes: {error}", file=sys.stderr)
        return 2
    try:
        converter = FunctionConverter(
            DATASET,
            {"nuscenes-devkit": metadata.version("nuscenes-devkit")},
            convert_scene_chunk,
            preload_devkit,
            (str(args.root), args.version),
        )
        summary = convert_to_cache(args, config, converter, tasks, desc=f"nuScenes {args.split}")
    except InputError as error:
        print(f"prepare_nuscenes: {error}", file=sys.stderr)
        return 2
    print(f"prepare_nuscenes: {summary.line()}")
    return summary.exit_code


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
