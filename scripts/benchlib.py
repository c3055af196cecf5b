"""What every `scripts/bench_*.py` shares: timers, CPU and wall medians over repeats, `--quick`.

A benchmark declares `QUICK_ARGS` (the arguments of a quick run: `--quick` on its command line
expands to them, and `bench_all.py` passes them), optionally `REPORT_ARGS` (arguments
bench_all always passes, e.g. `--markdown`), builds its parser with `bench_parser`, and exposes
`main(argv) -> int`, run by `run(main)`. Both declarations are literal tuples at module level:
bench_all reads them without importing the script.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class Timed(Generic[T]):
    """Wall-clock and CPU seconds (this process) of a call, and what it returned."""

    wall: float
    cpu: float
    result: T


@dataclass(frozen=True)
class Medians(Generic[T]):
    """Median wall-clock and CPU seconds over repeats, each repeat's times, the last result."""

    wall: float
    cpu: float
    walls: tuple[float, ...]
    cpus: tuple[float, ...]
    result: T


def timed(function: Callable[[], T]) -> Timed[T]:
    """One call of `function`, timed on the wall clock and in this process's CPU time."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = function()
    return Timed(time.perf_counter() - wall, time.process_time() - cpu, result)


def medians(function: Callable[[], T], repeats: int) -> Medians[T]:
    """`repeats` timed calls of `function` (at least one): their median wall and CPU times."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    runs = [timed(function) for _ in range(repeats)]
    walls = tuple(r.wall for r in runs)
    cpus = tuple(r.cpu for r in runs)
    return Medians(statistics.median(walls), statistics.median(cpus), walls, cpus, runs[-1].result)


def bench_parser(doc: str | None, quick_args: Sequence[str]) -> argparse.ArgumentParser:
    """An argument parser described by the first line of `doc`, with `--quick`."""
    parser = argparse.ArgumentParser(description=(doc or "").strip().splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"a quick run: same as {' '.join(quick_args) or 'the defaults'} "
        "(options given after it still win)",
    )
    return parser


def parse_args(
    parser: argparse.ArgumentParser, argv: Sequence[str] | None, quick_args: Sequence[str]
) -> argparse.Namespace:
    """Parse `argv` (default: sys.argv[1:]); with `--quick`, as if QUICK_ARGS came first."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if args.quick:
        args = parser.parse_args([*quick_args, *argv])
    return args


def run(main: Callable[[list[str]], int]) -> None:
    """Exit with `main(sys.argv[1:])`: the entry point of a benchmark script."""
    sys.exit(main(sys.argv[1:]))


def shuffled_read_rate(dataset: Any, samples: int, batch_size: int = 32, workers: int = 2) -> float:
    """Samples/s of a shuffled DataLoader over `dataset` (batched by its `collate`; a batch's
    size is the length of its first entry), after the first batch (worker start-up), for up
    to `samples` samples, seeded. torch is imported here: most benchmarks do not need it."""
    import torch
    from torch.utils.data import DataLoader, RandomSampler

    count = min(samples, len(dataset))
    sampler = RandomSampler(dataset, num_samples=count, generator=torch.Generator().manual_seed(0))
    loader = DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=workers,
        collate_fn=dataset.collate,
    )
    batches = iter(loader)
    first = len(next(iter(next(batches).values())))
    start = time.perf_counter()
    rest = sum(len(next(iter(batch.values()))) for batch in batches)
    seconds = time.perf_counter() - start
    return rest / seconds if rest and seconds > 0 else float(first) / max(seconds, 1e-9)
