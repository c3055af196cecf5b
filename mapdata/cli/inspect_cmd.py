"""`mapdata inspect DIR [--verify]`: summarize a cache; with --verify, check its integrity.

The summary includes the instance count of every class of the cache's config (centerline
too when the cache has it), read from the shards' `instance_class` column.
Exit codes: 0 sound, 1 verification found problems (or a shard's classes are unreadable),
2 bad arguments or unreadable manifest.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mapdata.cache.manifest import MANIFEST_NAME, Manifest
from mapdata.cache.verify import verify_cache
from mapdata.errors import InputError
from mapdata.types import ALL_CLASS_NAMES


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mapdata inspect", description=__doc__)
    parser.add_argument("dir", help="cache directory (holds manifest.json and part-*.parquet)")
    parser.add_argument(
        "--verify",
        action="store_true",
        help="recompute every shard's sha256 and row count and decode every page (default: off)",
    )
    return parser


def summary_lines(manifest: Manifest) -> list[str]:
    """The human-readable summary of a manifest."""
    config = manifest.config
    discarded = ", ".join(f"{k}={v}" for k, v in manifest.discarded.items()) or "none"
    size = sum(shard.num_bytes for shard in manifest.shards)
    per_sample = size / manifest.num_samples if manifest.num_samples else 0.0
    return [
        f"dataset/split: {manifest.dataset}/{manifest.split}",
        f"samples: {manifest.num_samples} in {len(manifest.shards)} shards, "
        f"{size / 1e6:.1f} MB ({per_sample / 1e3:.1f} KB/sample)",
        f"discarded: {discarded}",
        f"config: {config.to_json()}",
        f"config_hash: {config.config_hash}",
        f"format_version: {manifest.format_version}, library {manifest.library_version}, "
        + ", ".join(f"{k} {v}" for k, v in sorted(manifest.versions.items())),
        f"created_at: {manifest.created_at}",
    ]


def class_counts(directory: str | Path, manifest: Manifest) -> dict[str, int]:
    """Instances per class name of the config, over every shard (InputError naming a shard
    whose `instance_class` column cannot be read or holds a class the config lacks)."""
    totals = np.zeros(len(ALL_CLASS_NAMES), np.int64)
    for shard in manifest.shards:
        path = Path(directory) / shard.file
        try:
            column = pq.read_table(path, columns=["instance_class"])["instance_class"]
            ids = column.combine_chunks().flatten().to_numpy(zero_copy_only=False)
        except (OSError, pa.ArrowException, KeyError) as error:
            raise InputError(path, None, f"cannot read instance_class: {error}") from error
        known = [ALL_CLASS_NAMES.index(name) for name in manifest.config.classes]
        bad = ids[~np.isin(ids, known)]
        if len(bad):
            raise InputError(
                path, None, f"class id {int(bad[0])} is not one of {manifest.config.classes}"
            )
        totals += np.bincount(ids.astype(np.int64), minlength=len(ALL_CLASS_NAMES))
    return {name: int(totals[ALL_CLASS_NAMES.index(name)]) for name in manifest.config.classes}


def counts_line(counts: dict[str, int]) -> str:
    per_class = ", ".join(f"{n} {name}" for name, n in counts.items())
    return f"instances: {sum(counts.values())} ({per_class})"


def inspect_main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        manifest = Manifest.load(f"{args.dir}/{MANIFEST_NAME}")
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for line in summary_lines(manifest):
        print(line)
    try:
        print(counts_line(class_counts(args.dir, manifest)))
    except InputError as error:
        print(f"problem: {error} (--verify checks every shard)", file=sys.stderr)
        if not args.verify:
            return 1
    if not args.verify:
        return 0
    start = time.perf_counter()
    report = verify_cache(args.dir)
    seconds = time.perf_counter() - start
    for problem in report.problems:
        print(f"problem: {problem}", file=sys.stderr)
    verdict = "OK" if report.ok else f"FAILED ({len(report.problems)} problems)"
    print(f"verify: {verdict}: {report.shards} shards, {report.rows} rows, {seconds:.1f} s")
    return 0 if report.ok else 1


main = inspect_main


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
