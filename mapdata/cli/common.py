"""Options shared by the converters' command lines, and the GTConfig they describe."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Sequence
from typing import Any

from mapdata.cache.writer import CacheWriter
from mapdata.convert import ConversionSummary, Result, Task, run_conversion
from mapdata.types import GTConfig


def parse_roi(text: str) -> tuple[float, float, float, float]:
    """`LENGTHxWIDTH` (centred, e.g. 60x30) or `x_min,y_min,x_max,y_max` in metres."""
    try:
        if "x" in text.lower() and "," not in text:
            length, width = (float(v) for v in text.lower().split("x"))
            return (-length / 2, -width / 2, length / 2, width / 2)
        values = tuple(float(v) for v in text.split(","))
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"bad --roi {text!r}: {error}") from error
    if len(values) != 4:
        raise argparse.ArgumentTypeError(
            f"bad --roi {text!r}: want LENGTHxWIDTH or x_min,y_min,x_max,y_max"
        )
    return values  # type: ignore[return-value]


def add_conversion_options(parser: argparse.ArgumentParser, default_origin: str) -> None:
    """The options every converter CLI shares (DESIGN.md, "Command-line contract")."""
    defaults = GTConfig()
    group = parser.add_argument_group("ground truth")
    group.add_argument("--num-points", type=int, default=defaults.num_points)
    group.add_argument(
        "--roi",
        type=parse_roi,
        default=defaults.roi,
        help="LENGTHxWIDTH centred on the origin (60x30) or x_min,y_min,x_max,y_max",
    )
    group.add_argument("--origin", choices=["ego", "lidar"], default=default_origin)
    group.add_argument("--resolution", type=float, default=defaults.resolution, help="m/px")
    group.add_argument("--thickness", type=int, default=defaults.thickness, help="px")
    group.add_argument("--fill-ped-crossing", action="store_true")
    group.add_argument("--merged-mask", action="store_true", help="one merged mask channel")
    run = parser.add_argument_group("run")
    run.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    run.add_argument("--limit", type=int, default=None, help="stop after N new samples")
    run.add_argument("--overwrite", action="store_true", help="replace a cache of another config")
    run.add_argument("--shard-size", type=int, default=2000, help="samples per Parquet shard")
    run.add_argument("--executor", choices=["local", "ray"], default="local")
    run.add_argument(
        "--ray-address", default=None, help="Ray cluster address (with --executor ray)"
    )


def config_from_args(args: argparse.Namespace) -> GTConfig:
    """The GTConfig of parsed converter options; ValueError names a bad field."""
    return GTConfig(
        roi=args.roi,
        num_points=args.num_points,
        origin=args.origin,
        resolution=args.resolution,
        thickness=args.thickness,
        fill_ped_crossing=args.fill_ped_crossing,
        merged_mask=args.merged_mask,
    )


def convert_to_cache(
    args: argparse.Namespace,
    config: GTConfig,
    dataset: str,
    tasks: Sequence[Task],
    convert_fn: Callable[[Any, frozenset[str]], list[Result]],
    *,
    versions: dict[str, str],
    desc: str,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
) -> ConversionSummary:
    """Run a converter's tasks into the cache the shared options describe (out, split,
    overwrite, shard size, workers, limit, executor); InputError for a refused cache."""
    with CacheWriter(
        args.out,
        config,
        dataset,
        args.split,
        overwrite=args.overwrite,
        shard_size=args.shard_size,
        versions=versions,
    ) as writer:
        return run_conversion(
            tasks,
            convert_fn,
            writer,
            workers=args.workers,
            desc=desc,
            limit=args.limit,
            initializer=initializer,
            initargs=initargs,
            executor=args.executor,
            ray_address=args.ray_address,
        )
