"""Worker side of a distributed conversion: one task converted and written as its own shards.

A worker never touches the manifest. It converts its task, checks the samples as the cache
writer would, writes them into shard files whose indices come from a block the driver reserved
for this task (docs/cache.md, "Concurrent writers"), and returns the shards' manifest entries.
The driver lists them only when the task returns, so a shard written by an attempt that died
before returning stays unlisted: it is ignored, a retry writes under fresh names of the block
after it, and the driver deletes it once no task is running.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mapdata.cache.manifest import ShardInfo, shard_file_name
from mapdata.cache.shards import write_shard
from mapdata.errors import InputError
from mapdata.run.types import Result, Task, TaskConverter, TaskFailure, failure_of, sample_order
from mapdata.types import Discard, GTConfig, MapSample


@dataclass(frozen=True)
class ShardBlock:
    """Shard indices `first_index ... first_index + size - 1` of `out_dir`, for one task only."""

    out_dir: str
    first_index: int
    size: int

    def free_paths(self, count: int) -> list[Path]:
        """The first `count` shard paths of the block not taken yet (by this or an earlier
        attempt), in order; fewer if the block runs out. Stats only as many names as needed
        (each is a round trip on a network file system)."""
        free: list[Path] = []
        for index in range(self.first_index, self.first_index + self.size):
            if len(free) == count:
                break
            path = Path(self.out_dir) / shard_file_name(index)
            if not path.exists():
                free.append(path)
        return free


@dataclass(frozen=True)
class ShardJob:
    """Everything a worker needs to convert one task and write its shards."""

    converter: TaskConverter
    init_key: str  # equal for jobs whose converter needs the same worker_init
    task: Task
    skip_ids: frozenset[str]
    block: ShardBlock
    config: GTConfig
    dataset: str
    split: str
    shard_size: int
    row_group_size: int
    max_samples: int | None = None


@dataclass(frozen=True)
class ShardOutcome:
    """What a task returns to the driver: its listed-to-be shards, written ids, discards."""

    scene_id: str
    shards: list[ShardInfo] = field(default_factory=list)
    sample_ids: list[str] = field(default_factory=list)
    discards: list[Discard] = field(default_factory=list)
    failure: TaskFailure | None = None
    started: float | None = None  # time.time() when the task began (the worker was ready)


# The init_key of the converter this worker process last initialized, so that a devkit is
# loaded once per process and again only when a task brings another converter.
_last_init: dict[str, str] = {}


def ensure_initialized(converter: TaskConverter, init_key: str) -> None:
    """Run `converter.worker_init()` unless this process already ran it for `init_key`."""
    if _last_init.get("key") == init_key:
        return
    converter.worker_init()
    _last_init["key"] = init_key


def _checked_samples(job: ShardJob, results: Sequence[Result]) -> list[MapSample]:
    """New samples of the task in its own order, after the checks CacheWriter.add makes."""
    where = job.block.out_dir
    discarded = {r.sample_id for r in results if isinstance(r, Discard)}
    samples: list[MapSample] = []
    seen: set[str] = set()
    for result in results:
        if not isinstance(result, MapSample) or result.sample_id in job.skip_ids:
            continue
        if result.sample_id in seen:
            raise InputError(where, result.sample_id, "sample returned twice by one task")
        if result.sample_id in discarded:
            raise InputError(where, result.sample_id, "sample is both written and discarded")
        if (result.dataset, result.split) != (job.dataset, job.split):
            raise InputError(
                where,
                result.sample_id,
                f"sample is {result.dataset}/{result.split}, the cache {job.dataset}/{job.split}",
            )
        seen.add(result.sample_id)
        samples.append(result)
    return samples if job.max_samples is None else samples[: job.max_samples]


def write_block_shards(job: ShardJob, samples: Sequence[MapSample]) -> list[ShardInfo]:
    """Write `samples` as shards of at most `shard_size` rows under free names of the block."""
    rows = sorted(samples, key=sample_order)
    chunks = [rows[i : i + job.shard_size] for i in range(0, len(rows), job.shard_size)]
    paths = job.block.free_paths(len(chunks))
    if len(chunks) > len(paths):
        last = job.block.first_index + job.block.size - 1
        raise InputError(
            job.block.out_dir,
            None,
            f"{len(chunks)} shards do not fit the {len(paths)} free names left in the task's "
            f"shard block {job.block.first_index}..{last}; use a larger --shard-size",
        )
    return [
        write_shard(path, chunk, job.config, row_group_size=job.row_group_size)
        for path, chunk in zip(paths, chunks, strict=True)
    ]


def run_shard_job(job: ShardJob) -> ShardOutcome:
    """Convert one task and write its shards; bad input or a bug becomes a reported failure.

    A failure after some shards were written leaves them unlisted (the driver never sees their
    entries), so they can never show up as cache rows.
    """
    scene_id = job.task.scene_id
    started = None
    try:
        ensure_initialized(job.converter, job.init_key)
        started = time.time()
        results = job.converter.convert_task(job.task, job.skip_ids)
        samples = _checked_samples(job, results)
        shards = write_block_shards(job, samples)
    except Exception as error:
        return ShardOutcome(scene_id, failure=failure_of(scene_id, error), started=started)
    return ShardOutcome(
        scene_id,
        shards=shards,
        sample_ids=[s.sample_id for s in sorted(samples, key=sample_order)],
        discards=[r for r in results if isinstance(r, Discard)],
        started=started,
    )
