"""Benchmark `MapDataset(history=k)`: read + collate of shuffled batches against history=0.

A synthetic cache (realistic samples, scenes of `--scene-length` frames) is written once to a
temporary folder; each repeat reads and collates the same seeded shuffled batches through
`dataset.collate(dataset.__getitems__(indices))`, without history (the baseline, in the same
process) and with each `--history` value. Medians over `--repeats`.

    PYTHONPATH=. python scripts/bench_history.py --num-samples 2000 --history 1,2,4
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import benchlib
import numpy as np

from mapdata.cache.torch import MapDataset
from mapdata.cache.writer import CacheWriter
from mapdata.synthetic.cache_samples import jittered_samples, synthetic_samples
from mapdata.types import GTConfig

QUICK_ARGS = ("--num-samples", "300", "--batches", "40", "--repeats", "3")


def main(argv: list[str]) -> int:
    parser = benchlib.bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--num-samples", type=int, default=2000)
    parser.add_argument("--scene-length", type=int, default=40)
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--batches", type=int, default=200)
    parser.add_argument("--history", default="1,2,4", help="comma-separated k values")
    parser.add_argument("--repeats", type=int, default=5)
    args = benchlib.parse_args(parser, argv, QUICK_ARGS)
    ks = [int(k) for k in args.history.split(",")]
    if args.num_samples < args.batch_size or min(ks) < 1:
        print("bench_history: need num-samples >= batch-size and history values >= 1")
        return 2
    config = GTConfig()
    pool = synthetic_samples(min(50, args.num_samples), config, samples_per_scene=args.scene_length)
    samples = jittered_samples(pool, args.num_samples, samples_per_scene=args.scene_length)
    rng = np.random.default_rng(0)
    batches = [
        rng.choice(args.num_samples, args.batch_size, replace=False).tolist()
        for _ in range(args.batches)
    ]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "cache"
        with CacheWriter(path, config, "synthetic", "val") as writer:
            for sample in samples:
                writer.add(sample)
        print(
            f"{args.num_samples} samples, scenes of {args.scene_length}, {args.batches} shuffled "
            f"batches of {args.batch_size}, median of {args.repeats} repeats"
        )
        baseline = None
        for k in [0, *ks]:
            dataset = MapDataset(path, history=k)
            dataset.collate(dataset.__getitems__(batches[0]))  # warm: numba, file handles

            def read(dataset: MapDataset = dataset) -> None:
                for batch in batches:
                    dataset.collate(dataset.__getitems__(batch))

            result = benchlib.medians(read, args.repeats)
            per_batch = result.wall / args.batches * 1000
            baseline = per_batch if baseline is None else baseline
            print(
                f"history={k}: {per_batch:.2f} ms per batch (wall), "
                f"{result.cpu / args.batches * 1000:.2f} ms CPU, x{per_batch / baseline:.2f}"
            )
    return 0


if __name__ == "__main__":
    benchlib.run(main)
