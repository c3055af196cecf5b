"""Benchmark: the shuffled training read of a cache against what the DataLoader can carry.

Reads `--cache` (default: a synthetic road-scene cache written here) through a shuffled
DataLoader over `MapDataset` (`--workers` workers, batches of `--batch-size`), from the Parquet
shards and from the flat memory-mapped copy, and then the same DataLoader serving copies of one
real batch of that cache (no reading, no collating: only the workers' hand-over of the batch's
tensors to the main process), also without its "orderings" tensor and with the points alone.
The last three bound the first two: a read at the hand-over rate of its own tensors cannot
get faster by reading faster. Samples/s after the first batch, median over `--repeats`.

    PYTHONPATH=. python scripts/bench_read.py --cache CACHE_DIR [--samples 20000]
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path
from typing import Any

import torch
from benchlib import bench_parser, parse_args, run, shuffled_read_rate
from torch.utils.data import Dataset

from mapdata.cache.torch import MapDataset
from mapdata.synthetic.road_scenes import write_road_cache
from mapdata.types import GTConfig

QUICK_ARGS = ("--samples", "2000", "--repeats", "1")


class FixedBatches(Dataset):
    """Serves copies of one collated batch (its tensors as the DataLoader hands them over)."""

    def __init__(self, batch: dict[str, Any], size: int, keys: list[str]) -> None:
        self.batch = {k: v for k, v in batch.items() if k in keys}
        self.size = size

    def __len__(self) -> int:
        return self.size

    def __getitems__(self, indices: list[int]) -> int:
        return len(indices)

    def collate(self, count: int) -> dict[str, Any]:
        return {k: v[:count].clone() for k, v in self.batch.items()}


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--cache", type=Path, default=None, help="a cache directory")
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parse_args(parser, argv, QUICK_ARGS)
    with tempfile.TemporaryDirectory() as scratch:
        cache = args.cache or write_road_cache(
            Path(scratch) / "roads", max(args.samples, 64), 0, GTConfig()
        )
        flat = Path(scratch) / "flat"
        parquet = MapDataset(cache)
        flat_copy = MapDataset(cache, flat_dir=flat)
        one = parquet.collate(parquet.__getitems__(list(range(min(args.batch_size, len(parquet))))))
        tensors = [k for k, v in one.items() if isinstance(v, torch.Tensor)]
        per_sample = sum(one[k][0].numel() * one[k][0].element_size() for k in tensors)
        cases = [
            ("read, Parquet shards", parquet),
            ("read, flat copy", flat_copy),
            ("hand-over of its batch", FixedBatches(one, len(parquet), tensors)),
            (
                "hand-over without orderings",
                FixedBatches(one, len(parquet), [k for k in tensors if k != "orderings"]),
            ),
            ("hand-over of the points alone", FixedBatches(one, len(parquet), ["points"])),
        ]
        print(
            f"{cache}: {len(parquet)} samples, {per_sample / 1024:.0f} KiB of tensors per "
            f"sample ({', '.join(tensors)}); {args.workers} workers, batches of {args.batch_size}"
        )
        print("| what | samples/s |")
        print("|---|---:|")
        for name, dataset in cases:
            rates = [
                shuffled_read_rate(dataset, args.samples, args.batch_size, args.workers)
                for _ in range(max(1, args.repeats))
            ]
            print(f"| {name} | {statistics.median(rates):,.0f} |")
    return 0


if __name__ == "__main__":
    run(main)
