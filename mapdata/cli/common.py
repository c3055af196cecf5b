"""Options shared by the converters' command lines, their validation, and the run into a cache."""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

from mapdata.run.types import ConversionSummary, RunOptions, Task, TaskConverter
from mapdata.types import CLASS_SETS, MAX_THICKNESS, GTConfig


class CacheConverter(TaskConverter, Protocol):
    """What convert_to_cache needs of a dataset converter (mapdata.converters.base's
    DatasetConverter): a TaskConverter with the manifest's dataset name, devkit versions and
    the options besides GTConfig that decide which samples exist (the cache's identity)."""

    name: str

    def versions(self) -> dict[str, str]: ...

    def source_options(self) -> dict[str, str | int | float | bool]: ...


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


def format_roi(roi: tuple[float, float, float, float]) -> str:
    """An ROI as --roi takes it: `60x30` when centred on the origin, else its four bounds."""
    x_min, y_min, x_max, y_max = roi
    if x_min == -x_max and y_min == -y_max:
        return f"{x_max * 2:g}x{y_max * 2:g}"
    return ",".join(f"{value:g}" for value in roi)


def parse_classes(text: str) -> tuple[str, ...]:
    """A comma-separated class list, e.g. `divider,ped_crossing,boundary,centerline`."""
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    if names not in CLASS_SETS:
        choices = " or ".join(",".join(names) for names in CLASS_SETS)
        raise argparse.ArgumentTypeError(f"bad --classes {text!r}: want {choices}")
    return names


def add_conversion_options(parser: argparse.ArgumentParser, default_origin: str) -> None:
    """The options every converter CLI shares (docs/design.md, "Command-line contract")."""
    defaults = GTConfig()
    group = parser.add_argument_group("ground truth")
    group.add_argument(
        "--num-points",
        type=int,
        default=defaults.num_points,
        help="points per instance (default: %(default)s)",
    )
    group.add_argument(
        "--roi",
        type=parse_roi,
        default=defaults.roi,
        help="LENGTHxWIDTH centred on the origin (60x30) or x_min,y_min,x_max,y_max "
        f"(default: {format_roi(defaults.roi)})",
    )
    group.add_argument(
        "--origin",
        choices=["ego", "lidar"],
        default=default_origin,
        help="GT frame: the ego vehicle or the top lidar, x forward, y left (default: %(default)s, "
        "the MapTR baseline's frame for this dataset)",
    )
    group.add_argument(
        "--resolution", type=float, default=defaults.resolution, help="m/px (default: %(default)s)"
    )
    group.add_argument(
        "--thickness",
        type=int,
        default=defaults.thickness,
        help=f"mask line width, 1..{MAX_THICKNESS} px (default: %(default)s)",
    )
    group.add_argument(
        "--fill-ped-crossing",
        action="store_true",
        help="fill pedestrian crossings in the BEV mask instead of drawing their outline "
        "(default: off, outlines)",
    )
    group.add_argument(
        "--merged-mask",
        action="store_true",
        help="one merged mask channel instead of one per class (default: off)",
    )
    group.add_argument(
        "--classes",
        type=parse_classes,
        default=defaults.classes,
        help="map-element classes to build, by id order; add centerline for MapTRv2's fourth "
        f"class (default: {','.join(defaults.classes)})",
    )
    run = parser.add_argument_group("run")
    run.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes (default: %(default)s, the CPU count)",
    )
    run.add_argument(
        "--limit", type=int, default=None, help="stop after N new samples (default: no limit)"
    )
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a cache of another config (default: off, such a cache is refused)",
    )
    run.add_argument(
        "--shard-size", type=int, default=2000, help="samples per Parquet shard (default: 2000)"
    )
    run.add_argument(
        "--executor",
        choices=["local", "ray"],
        default="local",
        help="local: a pool of --workers processes; ray: one Ray task per scene or log "
        "(docs/ray.md) (default: %(default)s)",
    )
    run.add_argument(
        "--ray-address",
        default=None,
        help="Ray cluster address, with --executor ray (default: start a local Ray)",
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
        classes=args.classes,
    )


def _out_problem(out: Path) -> str | None:
    """Why `--out` cannot hold a cache (a file, or a directory this process cannot write),
    or None. Checks the nearest existing ancestor when the directory does not exist yet."""
    if out.exists() and not out.is_dir():
        return f"--out {out} is a file, not a directory"
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return f"--out {out}: {existing} is a file, not a directory"
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as error:
        return f"--out {out}: cannot write in {existing} ({error.strerror or error})"
    return None


def validate_conversion_args(args: argparse.Namespace) -> str | None:
    """The problem with the shared run options (`--out`, `--workers`, `--limit`,
    `--shard-size`, `--thickness`), or None; the CLIs exit 2 with it before any work."""
    if args.workers < 1:
        return f"--workers must be >= 1, got {args.workers}"
    if args.limit is not None and args.limit < 1:
        return f"--limit must be >= 1, got {args.limit}"
    if args.shard_size < 1:
        return f"--shard-size must be >= 1, got {args.shard_size}"
    if not 1 <= args.thickness <= MAX_THICKNESS:
        return f"--thickness must be 1..{MAX_THICKNESS} px, got {args.thickness}"
    return _out_problem(Path(args.out))


def run_options(args: argparse.Namespace, desc: str, started: float | None = None) -> RunOptions:
    """The RunOptions of parsed shared options; `started` begins the summary's start-up."""
    return RunOptions(
        workers=args.workers,
        limit=args.limit,
        desc=desc,
        executor=args.executor,
        ray_address=args.ray_address,
        started=started,
    )


def convert_to_cache(
    args: argparse.Namespace,
    config: GTConfig,
    converter: CacheConverter,
    tasks: Sequence[Task],
    *,
    desc: str | None = None,
    started: float | None = None,
) -> ConversionSummary:
    """Run a converter's tasks into the cache the shared options describe (out, split,
    overwrite, shard size, workers, limit, executor); InputError for a refused cache.

    `started` (time.time()) is where the summary's start-up begins (default: this call).
    Ctrl-C returns the partial summary (`interrupted`, exit code 130) after the workers have
    stopped and the samples converted so far are saved: a rerun resumes from there.
    """
    from mapdata.cache.writer import CacheWriter
    from mapdata.run.runner import ConversionInterrupted, run_conversion

    with CacheWriter(
        args.out,
        config,
        converter.name,
        args.split,
        overwrite=args.overwrite,
        shard_size=args.shard_size,
        versions=converter.versions(),
        source_options=converter.source_options(),
    ) as writer:
        options = run_options(args, desc or f"{converter.name} {args.split}", started)
        try:
            return run_conversion(tasks, converter, writer, options)
        except ConversionInterrupted as interrupt:
            return interrupt.summary
